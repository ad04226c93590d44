"""Caches for other tools: one USD stage per run (`taichi-sheets export DIR --format usd`).

The stage holds the particles as `UsdGeom.Points` (positions, velocities, widths = 2 × radius, and the
per-particle `flags`, `mass` and `liquid` index as primvars) and, for a 3D run with meshes, the surface as
`UsdGeom.Mesh`; one time sample per frame at time code = frame number, `timeCodesPerSecond` = the run's
fps, y up and metres (`metersPerUnit = 1`), the conventions Houdini (Solaris) and Blender read. Bubbles
(flag 32) stay in the same points with their flag, so a shader can pick them out. Needs the optional
extra `usd` (`pip install "taichi-sheets[usd]"`, usd-core)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import io as cache
from .errors import ConfigError

FORMATS = ("usd",)


def usd_unavailable() -> str | None:
    """Why USD export cannot run here, or None."""
    try:
        from pxr import Usd, UsdGeom  # noqa: F401
    except ImportError:
        return ('USD export needs usd-core: pip install "taichi-sheets[usd]" (or pip install usd-core)')
    return None


def _frames(d: Path, sub: str, exts) -> dict[int, Path]:
    return {int(p.stem): p for p in sorted((d / sub).glob("*.*")) if p.suffix in exts and p.stem.isdigit()}


def export_usd(d, out=None, progress=None) -> Path:
    """Write the run in folder `d` as one USD stage (default d/<scene>.usd); returns its path.
    `progress`: an iterable wrapper (a progress bar) over the frames."""
    d = Path(d)
    why = usd_unavailable()
    if why:
        raise ConfigError(why)
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt
    meta_path = d / "scene.json"
    if not meta_path.exists():
        raise ConfigError(f"export: {str(d)!r} holds no scene.json (not a taichi-sheets run folder)")
    meta = cache.read_json(meta_path)
    run = meta.get("run", {})
    dim, fps = int(run.get("dim", 3)), float(run.get("fps", 24.0))
    parts, meshes = _frames(d, "particles", (".ply",)), _frames(d, "mesh", (".ply", ".obj"))
    frames = sorted(set(parts) | set(meshes))
    if not frames:
        raise ConfigError(f"export: {str(d)!r} holds no particles/*.ply or mesh/*.ply frames")
    out = Path(out) if out else d / f"{Path(str(run.get('scene', 'run'))).stem}.usd"
    if out.exists() and out.is_dir():
        raise ConfigError(f"--out {str(out)!r} is a folder: name a file (.usd, .usda or .usdc)")
    if out.suffix not in (".usd", ".usda", ".usdc"):
        raise ConfigError(f"--out {str(out)!r}: the file name must end in .usd, .usda or .usdc")
    tmp = out.with_name(out.stem + ".tmp" + out.suffix)   # a stage is complete or absent
    if tmp.exists():
        tmp.unlink()
    stage = Usd.Stage.CreateNew(str(tmp))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(frames[0])
    stage.SetEndTimeCode(frames[-1])
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    world.GetPrim().SetCustomDataByKey("taichi_sheets:scene", str(run.get("scene", "")))
    pts = UsdGeom.Points.Define(stage, "/World/Particles") if parts else None
    if pts is not None:
        pv = UsdGeom.PrimvarsAPI(pts)
        flags_pv = pv.CreatePrimvar("flags", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex)
        mass_pv = pv.CreatePrimvar("mass", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex)
        liquid_pv = pv.CreatePrimvar("liquid", Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.vertex)
    mesh = UsdGeom.Mesh.Define(stage, "/World/Surface") if meshes and dim == 3 else None
    if mesh is not None:
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)   # a triangle mesh, not a subdivision cage
    from .particles import LIQUID_MASK, LIQUID_SHIFT
    for k in (progress(frames) if progress else frames):
        t = Usd.TimeCode(k)
        if pts is not None and k in parts:
            r = cache.read_ply(parts[k])
            x = np.stack([r["x"], r["y"], r["z"] if dim == 3 else np.zeros(len(r))], 1).astype(np.float32)
            v = np.stack([r["vx"], r["vy"], r["vz"] if dim == 3 else np.zeros(len(r))], 1).astype(np.float32)
            pts.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(x), t)
            pts.GetVelocitiesAttr().Set(Vt.Vec3fArray.FromNumpy(v), t)
            pts.GetWidthsAttr().Set(Vt.FloatArray.FromNumpy((2.0 * r["radius"]).astype(np.float32)), t)
            flags = r["flags"].astype(np.int32)
            flags_pv.Set(Vt.IntArray.FromNumpy(flags), t)
            mass_pv.Set(Vt.FloatArray.FromNumpy(r["mass"].astype(np.float32)), t)
            liquid_pv.Set(Vt.IntArray.FromNumpy(((flags & LIQUID_MASK) >> LIQUID_SHIFT).astype(np.int32)), t)
            lo, hi = (x.min(0), x.max(0)) if len(x) else (np.zeros(3), np.zeros(3))
            pts.GetExtentAttr().Set(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]), t)
        if mesh is not None and k in meshes:
            import trimesh
            m = trimesh.load(meshes[k], process=False, force="mesh")
            vtx = np.asarray(m.vertices, np.float32)
            tri = np.asarray(m.faces, np.int32)
            mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(vtx), t)
            mesh.GetFaceVertexCountsAttr().Set(Vt.IntArray.FromNumpy(np.full(len(tri), 3, np.int32)), t)
            mesh.GetFaceVertexIndicesAttr().Set(Vt.IntArray.FromNumpy(tri.reshape(-1)), t)
            lo, hi = (vtx.min(0), vtx.max(0)) if len(vtx) else (np.zeros(3), np.zeros(3))
            mesh.GetExtentAttr().Set(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]), t)
    stage.GetRootLayer().Save()
    del stage
    tmp.replace(out)
    return out
