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

from .funcs import cell_of, hash01, ivec3, lin, ncells, sample_velocity, unit, unlin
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
            if rho[lin(dim, cell_of(dim, x[p], dx, res), res)] < 0.5:
                fl[p] |= DEAD
                left += 1
    return left


@ti.kernel
def _pinch(dim: ti.template(), rho: ti.types.ndarray(), solid: ti.types.ndarray(), u: ti.types.ndarray(), res: ivec3,
           dx: ti.f32, dt: ti.f32, per_volume: ti.f32, seed: ti.i32, cap: ti.i32, out: ti.types.ndarray(),
           count: ti.types.ndarray()):
    """Air trapped where the liquid closes on itself (a rope folding onto its pile, a sheet onto the
    pool): an air cell (ρ < ½) with liquid on both sides along an axis, whose two faces there close
    at s = u(I) − u(I + e) > 0. The gap loses s·dt·Δx^(d−1) of air this substep; `per_volume` = η/V_b
    bubbles per m³ of it (η the trapped share). A Poisson draw with mean λ (Bernoulli on frac(λ))
    places each new bubble 0.75 Δx into the side holding more liquid."""
    for c in range(ncells(dim, res)):
        if solid[c] == 0 and rho[c] < 0.5:
            I = unlin(dim, c, res)
            for a in ti.static(range(dim)):
                e = unit(dim, a)
                if I[a] >= 1 and I[a] + 1 < res[a]:
                    lo = lin(dim, I - e, res)
                    hi = lin(dim, I + e, res)
                    if rho[lo] >= 0.5 and rho[hi] >= 0.5:
                        s = u[I][a] - u[I + e][a]
                        if s > 0.0:
                            lam = per_volume * s * dt * dx ** (dim - 1)
                            k = ti.cast(ti.floor(lam), ti.i32)
                            if hash01(c, seed, a) < lam - k:
                                k += 1
                            side = 1.0 if rho[hi] >= rho[lo] else -1.0
                            for j in range(k):
                                slot = ti.atomic_add(count[0], 1)
                                if slot < cap:
                                    for b in ti.static(range(dim)):
                                        out[slot, b] = (I[b] + 0.5) * dx
                                        if ti.static(b != a):
                                            out[slot, b] += (hash01(c, seed + 7 * j + 1, b) - 0.5) * dx
                                    out[slot, a] += side * 0.75 * dx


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
        self.entrain = sum(b.entrain for b in self.specs)
        vb = (4.0 / 3.0 if scene.dim == 3 else 1.0) * math.pi * self.radius ** scene.dim
        self.per_volume = self.entrain / vb if self.entrain > 0 else 0.0
        self.n_entrained = 0
        self._buf = self._count = None

    def positions(self, scene, rng):
        return [(seed(b, scene, rng), u) for b, u in zip(self.specs, self.speeds)]

    def entrain_at_folds(self, p, grid, dt: float, step: int, cap: int = 4096) -> int:
        """New bubbles where the liquid closes on itself this substep (`_pinch`); returns how many."""
        if self.per_volume <= 0.0:
            return 0
        if self._buf is None:
            self._buf = ti.ndarray(ti.f32, (cap, grid.dim))
            self._count = ti.ndarray(ti.i32, 1)
        self._count.fill(0)
        _pinch(grid.dim, grid.rho, grid.solid_cell, grid.u, grid.res3, grid.dx, dt, self.per_volume, int(step),
               cap, self._buf, self._count)
        k = min(int(self._count.to_numpy()[0]), cap)
        if k:
            x = self._buf.to_numpy()[:k].astype(float)
            p.add(x, np.zeros_like(x), m=0.0, flags=BUBBLE)
            self.n_entrained += k
        return k

    def rise(self, p, grid, dt: float) -> int:
        """Slip and removal at the surface; returns how many left."""
        if not self.specs or p.n == 0:
            return 0
        return int(_rise(grid.dim, p.x, p.v, p.flags, p.n, grid.rho, grid.u, grid.res3, grid.dx, self.speeds[0], dt))
