"""A drop falls into a pool: the seed of the crown splash; the pool then settles (leapfrog time
integration, `SolverParams.advection`: the default trapezoid adds energy to its sloshing).

Water in a 10 cm tank needs no viscous solve: over the scene's second, momentum diffuses √(νT) = 1 mm, under
a cell at the default res 64 (1.56 mm; ν·T/Δx² = 0.41, above the auto criterion's 0.1, so the scene says so).
Measured at res 64, 0.25 s (the splash; session 21): the surfaces with and without the solve lie 0.076 Δx apart
on average, two seeds with it 0.063 Δx; the kinetic energy differs by at most 0.5 % (seeds: 0.7 %); a substep
takes 1.46× as long with it (the split step projects twice). At res 32 (ν·T/Δx² = 0.10): 0.115 vs 0.088 Δx.

The pool is deep, so the scene samples it adaptively (Ando Alg. 2, `adaptive.enabled=true`; `--set
adaptive.enabled=false` for one particle size everywhere): only the surface and the splash need 8 particles per
cell. Measured at res 64 over the scene's 48 frames (`taichi-sheets bench adaptive --res 64 --frames 48`, both runs
in one process; session 22): 2.84× fewer particles at 1 s (638 k → 224 k), the 48 frames 624 → 463 s of
simulation, a substep 1.36× faster, the surfaces 0.37 Δx apart on average (two splashes: the jets differ), mass to
4e-10. `run drop` at its defaults: 482 s of simulation (8 min 13 s with the cache) against 2251 s for the code issue
15 timed (9c636dc, 1558 s on that session's machine), both on the same machine. The settled pool (res 24 and 32,
2–2.5 s) reads 1.4–1.5x the particle-scale roughness of a non-adaptive run (tests/test_surface.py, within its bound):
a merged particle splits only when it reaches a cell beside air, and its random children arrive at the surface
unrelaxed; `adaptive.split_depth=2` measured as smooth as without, with 10x the merges and splits once settled."""
from taichi_sheets.scene import LiquidBody, Scene
from taichi_sheets.shapes import Box, Sphere

SUMMARY = "a water drop falls into a pool (the seed of the crown splash)"


def build(dim: int = 3, size: float = 0.1, pool_depth: float = 0.3, radius: float = 0.12,
          height: float = 0.6, speed: float = 1.0) -> Scene:
    """Cube of side `size` (m); pool, drop radius and drop centre height as fractions of it;
    the drop starts moving down at `speed` (m/s)."""
    L = size
    ext = (L, L) if dim == 2 else (L, L, L)
    c = (0.5 * L, height * L) if dim == 2 else (0.5 * L, height * L, 0.5 * L)
    pool_hi = (L, pool_depth * L) if dim == 2 else (L, pool_depth * L, L)
    v = (0.0, -speed) if dim == 2 else (0.0, -speed, 0.0)
    return Scene("drop", dim, ext,
                 liquids=[LiquidBody(Box((0.0,) * dim, pool_hi)), LiquidBody(Sphere(c, radius * L), v)],
                 res=64, frames=48, fps=48, description=SUMMARY,
                 params=dict(size=size, pool_depth=pool_depth, radius=radius, height=height, speed=speed),
                 camera=dict(tank="glass"),
                 # the pool must come to rest after the splash: the trapezoid kept it sloshing to the lid for
                 # seconds (res 32, 4 s: RMS speed 0.10 m/s, liquid at the lid), the leapfrog lets it settle
                 # (0.026 m/s, top 1 cm above the pool; surface 5x smoother); no viscous solve, adaptive
                 # sampling of the deep pool (docstring)
                 solver={"advection": "leapfrog", "viscosity.enabled": "false", "adaptive.enabled": "true"})
