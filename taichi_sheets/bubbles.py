"""Small air bubbles carried by the liquid (SPEC §12): flagged particles with no liquid mass (so no
stage of the liquid sees them: P2G, density, springs and insertion all weigh by mass), advected with
the liquid and rising through it at their terminal slip speed, gone when they reach the surface.

The slip: a clean bubble much smaller than a cell in a viscous liquid reaches its terminal speed in
τ = ρr²/(9μ) (the added mass ½ρV against the Hadamard–Rybczynski drag 4πμrU; 5e-5 s for 0.5 mm in
10 Pa·s honey), far below a substep, so it moves with the liquid plus U = ρgr²/(3μ) upward
(Hadamard & Rybczynski: a rigid sphere would be the Stokes 2ρgr²/(9μ)). Where that formula's
Reynolds number 2ρUr/μ exceeds 1 (water), U is capped by the wave-analogy terminal speed of
Mendelson (1967), √(2σ/(ρd) + gd/2), d = 2r, which holds for millimetre bubbles in water.
"""
import math

import numpy as np
import taichi as ti

from .funcs import ivec3, lin, sample_velocity
from .particles import DEAD

BUBBLE = 32  # particle flag: an air bubble (mass 0)


def rise_speed(radius: float, density: float, viscosity: float, sigma: float, g: float) -> float:
    """Terminal rise speed (m/s) of a clean bubble of `radius` m (see the module's docstring)."""
    if g <= 0:
        return 0.0
    u = density * g * radius ** 2 / (3.0 * viscosity) if viscosity > 0 else math.inf
    d = 2.0 * radius
    cap = math.sqrt(2.0 * sigma / (density * d) + 0.5 * g * d)
    return min(u, cap)


@ti.kernel
def _rise(dim: ti.template(), x: ti.types.ndarray(), v: ti.types.ndarray(), fl: ti.types.ndarray(), n: ti.i32,
          rho: ti.types.ndarray(), u: ti.types.ndarray(), res: ivec3, dx: ti.f32, up: ti.f32, dt: ti.f32) -> ti.i32:
    """Bubbles slip up by U·dt (after advection with the liquid); their velocity is the liquid's
    there plus the slip. A bubble whose cell holds no liquid (density level ρ < ½) has reached the
    surface: it goes."""
    left = 0
    for p in range(n):
        if (fl[p] & BUBBLE) != 0 and (fl[p] & DEAD) == 0:
            y = x[p][1] + up * dt
            x[p][1] = ti.min(y, res[1] * dx * (1.0 - 1e-6))
            vel = sample_velocity(dim, u, x[p], dx, res)
            vel[1] += up
            v[p] = vel
            I = ti.Vector([0] * dim)
            for b in ti.static(range(dim)):
                I[b] = ti.min(ti.max(ti.cast(ti.floor(x[p][b] / dx), ti.i32), 0), res[b] - 1)
            if rho[lin(dim, I, res)] < 0.5:
                fl[p] |= DEAD
                left += 1
    return left


def seed(spec, scene, rng) -> np.ndarray:
    """`spec.count` positions uniformly inside `spec.region` and inside the scene's liquid (rejection
    sampling with the seeded generator: reproducible)."""
    lo, hi = (np.asarray(b, float)[: scene.dim] for b in spec.region.bounds())
    lo = np.maximum(lo, 0.0)
    hi = np.minimum(hi, np.asarray(scene.size, float))
    out = []
    for _ in range(50):
        pts = rng.uniform(lo, hi, size=(4 * spec.count + 16, scene.dim))
        ok = spec.region.sdf(pts) < 0
        if scene.liquids:
            ok &= np.min([b.shape.sdf(pts) for b in scene.liquids], axis=0) < 0
        for s in scene.solids:
            ok &= s.shape.sdf(pts) > 0
        out.extend(pts[ok][: spec.count - len(out)])
        if len(out) >= spec.count:
            break
    return np.asarray(out, float).reshape(-1, scene.dim)


class BubbleSet:
    """The scene's bubbles: their (one) radius and rise speed, seeding and the per-substep slip."""

    def __init__(self, scene, gravity: float):
        self.specs = list(scene.bubbles)
        mat = scene.material
        self.speeds = [rise_speed(b.radius, mat.density, mat.viscosity, mat.surface_tension, gravity)
                       for b in self.specs]
        self.radius = self.specs[0].radius if self.specs else 0.0

    def positions(self, scene, rng):
        return [(seed(b, scene, rng), u) for b, u in zip(self.specs, self.speeds)]

    def rise(self, p, grid, dt: float) -> int:
        """Slip and removal at the surface; returns how many left."""
        if not self.specs or p.n == 0:
            return 0
        return int(_rise(grid.dim, p.x, p.v, p.flags, p.n, grid.rho, grid.u, grid.res3, grid.dx, self.speeds[0], dt))
