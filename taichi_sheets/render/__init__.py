"""Headless rendering (SPEC §5): camera presets, a Taichi ray tracer over the reconstructed surface
field, and image output. `render_frame` turns one particle frame into an RGB image."""
import numpy as np
import taichi as ti

from .camera import Camera, preset
from .optics import Optics, optics_for
from . import tracer

SUN = np.array([0.45, 0.8, 0.35]) / np.linalg.norm([0.45, 0.8, 0.35])
TANKS = ("none", "matte", "glass")   # how the domain's side walls are drawn (tracer's `tank` 0, 1, 2)


_BUFFERS: dict = {}


def _buffer(shape):
    """Taichi arrays reused across frames of one shape (allocating them per frame grows memory); a
    leading string names a second buffer of the same shape."""
    key = tuple(shape)
    dims = tuple(int(k) for k in shape if not isinstance(k, str))
    if key not in _BUFFERS:
        if len(_BUFFERS) > 8:
            _BUFFERS.clear()
        _BUFFERS[key] = ti.ndarray(ti.f32, dims)
    return _BUFFERS[key]


def bubble_field(shape, origin, h: float, centres: np.ndarray, radius: float) -> np.ndarray:
    """Air bubbles as a field on the surface's nodes: 1 − |x − c|/(2r) (max over bubbles), so the level
    ½ is each bubble's sphere; r at least 0.75 h so that the marcher (steps of 0.6 h) sees it."""
    out = np.zeros(shape, np.float32)
    r = max(float(radius), 0.75 * h)
    reach = int(np.ceil(2 * r / h)) + 1
    idx = np.arange(-reach, reach + 1)
    off = np.stack(np.meshgrid(idx, idx, idx, indexing="ij"), -1).reshape(-1, 3)
    hi = np.array(shape) - 1
    for c in np.asarray(centres, float).reshape(-1, 3):
        base = np.round((c - origin) / h).astype(int)
        nodes = base + off
        ok = np.all((nodes >= 0) & (nodes <= hi), axis=1)
        nodes = nodes[ok]
        val = 1.0 - np.linalg.norm(origin + nodes * h - c, axis=1) / (2 * r)
        t = tuple(nodes.T)
        out[t] = np.maximum(out[t], val.astype(np.float32))
    return out


def render_field(field: np.ndarray, origin, h: float, level: float, size, camera: Camera, optics: Optics,
                 width: int = 640, height: int = 360, spp: int = 4, wall=None, bubbles=None, tank: str = "none",
                 exposure: float = 1.0, normal_smoothing: float = 1.0, props=None) -> np.ndarray:
    """RGB uint8 image of the liquid f > level in a field sampled on nodes origin + I·h (m); `wall`: a
    collider's plane (point, normal) drawn inside the domain [0, size]; `bubbles`: (centres (N, 3),
    radius m) of air bubbles drawn as inclusions inside the liquid; `tank`: the domain's side walls
    drawn as a container (none, matte: the far walls, glass: all four); `normal_smoothing`: the
    shading normals are the gradient of the field under a Gaussian of this many nodes (0: the field's
    own), which takes the particle-scale crumple out of a calm surface's highlights without moving the
    surface (thin sheets and drops keep their outline); `props`: (N, 8) capped cylinders drawn as matte
    solids (centre, unit axis, radius, half length; m), a scene's plate and nozzle."""
    if tank not in TANKS:
        from ..errors import ConfigError
        raise ConfigError(f"--tank {tank!r} is not valid: one of {', '.join(TANKS)}")
    if not (8 <= width <= 8192 and 8 <= height <= 8192):
        from ..errors import ConfigError
        raise ConfigError(f"image size {width}×{height} is out of range: valid range [8, 8192] pixels per side")
    size = np.asarray(size, float)
    f = np.ascontiguousarray(field, dtype=np.float32)
    on = np.argwhere(f > 0.25 * level)
    if len(on):
        lo = np.asarray(origin) + (on.min(0) - 2) * h
        hi = np.asarray(origin) + (on.max(0) + 2) * h
    else:
        lo = hi = np.asarray(origin, float)
    fd = _buffer(f.shape)
    fd.from_numpy(f)
    nd = fd
    if normal_smoothing > 0:
        from scipy.ndimage import gaussian_filter
        nd = _buffer(("normals",) + tuple(f.shape))
        nd.from_numpy(gaussian_filter(f, float(normal_smoothing), mode="nearest"))
    img = _buffer((height, width, 3))
    nb = 0 if bubbles is None else len(np.asarray(bubbles[0]).reshape(-1, 3))
    bub_r = max(float(bubbles[1]), 0.75 * h) if nb else 0.0
    if nb:
        bd = _buffer(("bubbles",) + tuple(f.shape))
        bd.from_numpy(bubble_field(f.shape, np.asarray(origin, float), float(h), bubbles[0], bubbles[1]))
    else:
        bd = fd  # unread
    fwd, right, up = camera.basis()
    v3 = lambda a: ti.Vector([float(c) for c in a])  # noqa: E731
    checker = max(size) / 8.0
    pr = np.zeros((1, 8), np.float32) if props is None or len(props) == 0 else np.asarray(props, np.float32)
    pd = _buffer(("props",) + pr.shape)
    pd.from_numpy(pr)
    tracer.render(fd, nd, v3(origin), float(h), ti.Vector(list(f.shape)), float(level), v3(lo), v3(hi),
                  v3(camera.position), v3(fwd), v3(right), v3(up), float(np.tan(np.radians(camera.fov_deg) / 2)),
                  width, height, int(spp), v3(SUN), checker, optics.ior, v3(optics.absorption),
                  float(optics.scattering), v3(optics.albedo), float(max(8.0, sum(optics.absorption) / 3 +
                                                                          optics.scattering, 40.0 / max(size))),
                  v3(wall[0] if wall else (0, 0, 0)), v3(wall[1] if wall else (0, 1, 0)), int(wall is not None),
                  v3(size), bd, int(nb > 0), bub_r, TANKS.index(tank), float(exposure), pd,
                  0 if props is None else len(props), img)
    return (np.clip(img.to_numpy(), 0.0, 1.0) * 255 + 0.5).astype(np.uint8)


def render_frame(x: np.ndarray, dx: float, size, material: str = "water", hints: dict | None = None,
                 angle: float = 0.0, width: int = 640, height: int = 360, spp: int = 4, surface_params=None):
    """Reconstruct the surface of particle positions x (N, 3) and render it; returns (image, surface
    object, field) so a caller can also mesh the field."""
    from ..surface import SurfaceParams, reconstruct
    surf, f, _ = reconstruct(np.asarray(x, float), dx, size, surface_params or SurfaceParams(), mesh=False)
    cam = preset(size, hints, angle, width / height)
    img = render_field(f, surf.origin, surf.h, surf.level, size, cam, optics_for(material), width, height, spp)
    return img, surf, f


__all__ = ["Camera", "bubble_field", "preset", "optics_for", "render_field", "render_frame", "SUN", "TANKS"]
