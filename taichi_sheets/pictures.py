"""From particle frames to pictures and meshes: the surface mesh (mesh/NNNN.ply), the ray-traced
image (render/NNNN.png), turntables and MP4 videos. Used by `run` as it goes and by `render`.
2D runs (and `--preview`) get the fast particle images of preview.py instead."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import io as cache
from .errors import ConfigError

TANKS = ("auto", "none", "matte", "glass")   # --tank: auto takes the scene's hint; the rest, render.TANKS


def check_tank(tank: str) -> None:
    if tank not in TANKS:
        raise ConfigError(f"--tank {tank!r} is not valid: one of {', '.join(TANKS)}")


def size3(size) -> np.ndarray:
    """A domain's size as three numbers (a 2D domain has no depth)."""
    size = np.asarray(size, float)
    return np.append(size, 0.0) if size.size == 2 else size


@dataclass
class PictureSettings:
    width: int = 640
    height: int = 360
    spp: int = 4            # jittered samples per pixel
    preview: bool = False   # particles as shaded spheres instead of the ray-traced surface
    mesh_format: str = "ply"
    tank: str = "auto"      # the domain's side walls: none, matte, glass; auto: the scene's camera hint (or none)

    def __post_init__(self):
        if not (8 <= self.width <= 8192) or not (8 <= self.height <= 8192):
            raise ConfigError(f"--width {self.width} / --height {self.height} is out of range: valid range "
                              "[8, 8192] pixels")
        if not (1 <= self.spp <= 256):
            raise ConfigError(f"--spp {self.spp} is out of range: valid range [1, 256] samples per pixel")
        check_tank(self.tank)
        if self.mesh_format not in ("ply", "obj"):
            raise ConfigError(f"--mesh-format {self.mesh_format!r} is not valid: one of ply, obj")


class Pictures:
    """Everything needed to turn frames of one run (dimension, grid, material, camera hints) into
    images and meshes."""

    def __init__(self, dim: int, dx: float, size, material: str, hints: dict | None, settings: PictureSettings,
                 walls=(), view=None, box=None, props=None):
        """`walls`: the (point, normal) of the scene's planar colliders (3D renders draw the first);
        `view`: the camera the user asked for (render.camera.View; default the three-quarter preset);
        `box`: (lo, hi) that every frame's picture keeps in view (default the domain); `props`: the (N, 8)
        capped cylinders drawn as solids (`props_of`)."""
        from .render.camera import View
        self.dim, self.dx, self.size = dim, float(dx), np.asarray(size, float)
        self.material, self.hints, self.s = material, hints or {}, settings
        self.walls = [(tuple(p), tuple(n)) for p, n in walls]
        self.view = view or View()
        self.box = (np.zeros(3), size3(self.size)) if box is None else (np.asarray(box[0], float), np.asarray(box[1], float))
        self.tank = str(self.hints.get("tank", "none")) if settings.tank == "auto" else settings.tank
        self.props = np.zeros((0, 8)) if props is None else np.asarray(props, float).reshape(-1, 8)

    def camera(self, angle: float = 0.0, turntable: bool = False):
        """The sequence's one camera (turned by `angle` about the vertical for a turntable)."""
        return self.view.camera(*self.box, self.hints, self.s.width / self.s.height, angle, turntable)

    def image(self, x: np.ndarray, angle: float = 0.0, field=None, bubbles=None, turntable: bool = False) -> np.ndarray:
        """The liquid of particle positions x (or a ready `field`), with `bubbles` (centres, radius m)
        drawn as air inclusions (3D ray-traced images only)."""
        s = self.s
        if (self.dim == 2 or s.preview) and x is not None:
            from .preview import render_particles, render_spheres
            from .materials import PRESETS
            color = PRESETS[self.material].color if self.material in PRESETS else (0.75, 0.88, 1.0)
            if self.dim == 2:
                return render_particles(x, self.size, color, s.width, None, angle=angle, spacing=0.5 * self.dx)
            return render_spheres(x, 0.5 * self.dx, self.camera(angle, turntable), self.size, color,
                                  s.width, s.height)
        from .render import optics_for, render_field
        surf, f = field if field is not None else self.field(x)
        return render_field(f, surf.origin, surf.h, surf.level, self.size, self.camera(angle, turntable),
                            optics_for(self.material), s.width, s.height, s.spp,
                            self.walls[0] if self.walls else None, bubbles, self.tank, props=self.props)

    def field(self, x):
        if getattr(self, "_rec", None) is None:
            from .surface import Reconstructor
            self._rec = Reconstructor(self.dx, self.size)
        surf, f, _ = self._rec(np.asarray(x, float), mesh=False)
        return surf, f

    def frame(self, x: np.ndarray, out: Path, frame: int, render: bool = True, mesh: bool = True,
              bubbles=None) -> None:
        """Write mesh/NNNN.ply (3D) and render/NNNN.png for one frame (each only if asked); x the
        liquid's particles, `bubbles` (centres, radius m) air inclusions in the image."""
        field = None
        if mesh and self.dim == 3:
            field = self.field(x)
            surf, f = field
            m = surf.mesh(f)
            (out / "mesh").mkdir(exist_ok=True)
            path = out / "mesh" / cache.frame_name(frame, self.s.mesh_format)
            if m is not None:
                tmp = path.with_name(path.name + ".tmp")
                m.export(tmp, file_type=self.s.mesh_format)
                tmp.replace(path)
        if render:
            import imageio.v3 as iio
            (out / "render").mkdir(exist_ok=True)
            path = out / "render" / cache.frame_name(frame, "png")
            tmp = path.with_name(path.stem + ".tmp.png")
            iio.imwrite(tmp, self.image(x, field=None if self.s.preview else field,
                                        bubbles=bubbles if bubbles is not None and len(bubbles[0]) else None))
            tmp.replace(path)


def mesh_field(path: Path, dx: float, size, refine: int = 2):
    """A field the renderer can march (1 inside, 0 outside, level 0.5) from a closed mesh file (a
    cache that holds meshes and no particles): voxelised at the surface grid's spacing, filled,
    and smoothed over about one voxel."""
    import trimesh
    from scipy.ndimage import gaussian_filter

    from .surface import Surface
    mesh = trimesh.load(path, force="mesh")
    surf = Surface(dx, size, calibrate=False)
    f = np.zeros(surf.nres, np.float32)
    if len(mesh.faces):
        pts = mesh.voxelized(pitch=surf.h).fill().points
        idx = np.round((pts - surf.origin) / surf.h).astype(int)
        ok = np.all((idx >= 0) & (idx < np.array(surf.nres)), axis=1)
        f[tuple(idx[ok].T)] = 1.0
        f = gaussian_filter(f, 0.7).astype(np.float32)
    surf.level = 0.5
    return surf, f


def read_positions(ply: Path, dim: int) -> np.ndarray:
    """The liquid's particle positions in a cache frame (bubbles left out)."""
    return read_frame(ply, dim)[0]


def read_frame(ply: Path, dim: int):
    """A cache frame's liquid positions and its bubbles (centres, radius m; None when it has none)."""
    from .bubbles import BUBBLE
    rec = cache.read_ply(ply)
    x = np.stack([rec["x"], rec["y"], rec["z"]], 1)[:, :dim].astype(float)
    bub = (rec["flags"] & BUBBLE) != 0
    bubbles = None
    if bub.any() and dim == 3:
        bubbles = (x[bub], float(rec["radius"][bub].max()))
    liq, rad = x[~bub], np.asarray(rec["radius"][~bub], float)
    if rad.size and rad.max() > 1.01 * rad.min():  # adaptive sampling's merged particles: r = d0·ℓ^(1/d)
        from .adaptive import unit_points
        d0 = float(rad.min())
        liq = unit_points(liq, np.rint((rad / d0) ** dim).astype(int), d0, dim)
    return liq, bubbles


def liquid_bounds(files, dim: int, pad: float):
    """(lo, hi) of the liquid over every frame of a cache (particles grown by `pad` (m), or meshes):
    the box one fixed camera keeps in view for the whole sequence; None when no frame holds liquid."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for f in files:
        if f.parent.name == "mesh":
            import trimesh
            b = trimesh.load(f, force="mesh").bounds
            if len(b):
                lo, hi = np.minimum(lo, b[0]), np.maximum(hi, b[1])
            continue
        x = read_positions(f, dim)
        if len(x):
            x3 = np.pad(x, ((0, 0), (0, 3 - dim)))
            lo, hi = np.minimum(lo, x3.min(0) - pad), np.maximum(hi, x3.max(0) + pad)
    if not np.all(np.isfinite(lo)):
        return None
    if dim == 2:
        lo[2] = hi[2] = 0.0
    return lo, hi


def for_cache(d: Path, settings: PictureSettings, view=None, box=None) -> tuple[Pictures, list[Path]]:
    """The pictures of a cache and its frames: particles/*.ply, or else mesh/*.ply|obj; the camera
    (`view`, a render.camera.View) frames `box` (lo, hi), by default the liquid's bounds over all frames."""
    meta_path = d / "scene.json"
    files = sorted((d / "particles").glob("*.ply"))
    if not files:
        files = sorted(p for p in (d / "mesh").glob("*.*") if p.suffix in (".ply", ".obj"))
    if not meta_path.exists() or not files:
        raise ConfigError(f"render: {str(d)!r} holds no scene.json with particles/*.ply or mesh/*.ply cache")
    m = cache.read_json(meta_path)
    dim = int(m["run"]["dim"])
    size = np.array(m["grid"]["cells"]) * m["grid"]["dx_m"]
    mat = m.get("scene", {}).get("material", {}).get("name", "water")
    hints = m.get("scene", {}).get("camera", {})
    dx = m["grid"]["dx_m"]
    # particles: + the reach of an isolated particle's kernel (k_n·r_iso = 1.5 d0), so that the bounds of a cache
    # of particles and of its meshes agree; but the walls hold the liquid
    if box is None:
        box = liquid_bounds(files, dim, 0.75 * dx)
    if box is not None:
        box = (np.maximum(box[0], -0.5 * dx), np.minimum(box[1], size3(size) + 0.5 * dx))
    return Pictures(dim, m["grid"]["dx_m"], size, mat, hints, settings, walls_of(m.get("scene", {})), view,
                    box, props_of(m.get("scene", {}), size)), files


def render_frames(d: Path, pics: Pictures, files, force: bool = False, mesh: bool = False, progress=None) -> int:
    """render/NNNN.png (and mesh/NNNN.ply with `mesh`) for the cache frames `files`; a finished image is
    kept unless `force` (re-running continues where it stopped). Returns how many were made."""
    done = 0
    for f in (progress(files) if progress else files):
        frame = int(f.stem)
        png = d / "render" / cache.frame_name(frame, "png")
        if png.exists() and not force and not mesh:
            continue
        if f.parent.name == "mesh":  # a cache of meshes only: render them
            import imageio.v3 as iio
            png.parent.mkdir(exist_ok=True)
            tmp = png.with_name(png.stem + ".tmp.png")
            iio.imwrite(tmp, pics.image(None, 0.0, mesh_field(f, pics.dx, pics.size)))
            tmp.replace(png)
        else:
            x, bubbles = read_frame(f, pics.dim)
            pics.frame(x, d, frame, render=True, mesh=mesh, bubbles=bubbles)
        done += 1
    return done


def render_chunk(d: str, settings: PictureSettings, view, box, arch: str, names: list, force: bool,
                 mesh: bool) -> int:
    """One worker's share of `render DIR --workers N` (a Ray task): the frames named `names`, with the
    camera the driver fitted (`box`), so every worker frames the sequence alike."""
    from . import backend
    backend.init(arch, quiet=True)
    pics, files = for_cache(Path(d), settings, view, box)
    pick = set(names)
    return render_frames(Path(d), pics, [f for f in files if f.name in pick], force, mesh)


def props_of(scene_desc: dict, size) -> np.ndarray:
    """The solids a picture draws besides planes, as (N, 8) capped cylinders (centre, unit axis, radius,
    half length; m): the scene's cylinder colliders, and its nozzles when the scene's camera hints say
    `nozzle=True` (a tube 1.3× the mouth's radius, from the mouth back along the jet to the domain's
    boundary)."""
    out = []
    for shape in _shapes(scene_desc):
        if shape.get("type") == "Cylinder" and len(shape.get("center", ())) == 3:
            a = np.zeros(3)
            a[int(shape.get("axis", 1))] = 1.0
            out.append([*shape["center"], *a, shape["radius"], shape["half_height"]])
    if scene_desc.get("camera", {}).get("nozzle"):
        size = np.asarray(size, float)
        for e in scene_desc.get("emitters", []):
            c, v = np.asarray(e["center"], float), np.asarray(e["velocity"], float)
            if c.size != 3 or np.linalg.norm(v) == 0:
                continue
            back = -v / np.linalg.norm(v)
            # how far the tube runs back before it leaves the domain
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.where(back > 0, (size - c) / back, np.where(back < 0, -c / back, np.inf))
            length = float(np.min(t))
            if np.isfinite(length) and length > 0:
                out.append([*(c + 0.5 * length * back), *back, 1.3 * e["radius"], 0.5 * length])
    return np.asarray(out, float).reshape(-1, 8)


def _shapes(scene_desc: dict):
    """The shapes of the colliders in a scene's description (`Scene.describe`)."""
    for sd in scene_desc.get("solids", []):
        yield sd.get("shape", sd) if isinstance(sd, dict) else {}


def walls_of(scene_desc: dict) -> list:
    """(point, normal) of the planar colliders in a scene's description (`Scene.describe`)."""
    out = []
    for shape in _shapes(scene_desc):
        if shape.get("type") == "Plane" and len(shape.get("point", ())) == 3:
            out.append((shape["point"], shape["normal"]))
    return out


def video(frames_dir: Path, out_path: Path, fps: float) -> Path:
    """Assemble frames_dir/*.png into an H.264 MP4 (the `video` extra: imageio-ffmpeg)."""
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        raise ConfigError("--video needs ffmpeg: pip install 'taichi-sheets[video]' (imageio-ffmpeg)") from None
    import imageio.v2 as iio2
    import imageio.v3 as iio
    frames = sorted(frames_dir.glob("*.png"))
    if not frames:
        raise ConfigError(f"--video: no images in {frames_dir}")
    tmp = out_path.with_name(out_path.stem + ".tmp.mp4")
    with iio2.get_writer(str(tmp), fps=max(1.0, float(fps)), codec="libx264", quality=8,
                         macro_block_size=1, format="FFMPEG") as w:
        for f in frames:
            w.append_data(iio.imread(f)[..., :3])
    tmp.replace(out_path)
    return out_path
