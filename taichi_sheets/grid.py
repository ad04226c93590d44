"""The MAC grid: every grid array, allocated once, each with its meaning and unit.

Static solids (the scene's colliders and the domain walls) are rasterised here with NumPy at set-up:
a node-based solid distance, a per-cell solid flag and per-face open fractions (Batty et al. 2007).
"""

import numpy as np
import taichi as ti

from .shapes import union_sdf

W_MIN = 1e-6  # open face fractions below this are round-off (a collider face on a grid line): closed

SOLID, LIQUID, AIR = 0, 1, 2


def full_lattice_density(dim: int, dx: float, at: np.ndarray, h: float) -> float:
    """Σ W_smooth(|x_j − at|, h) over the full seeding lattice (spacing d0 = Δx/2, SPEC §1):
    the normaliser that makes a filled region read ρ ≈ 1 (Ando Eq. 12)."""
    d0 = 0.5 * dx
    k = int(np.ceil(h / d0)) + 2
    ax = (np.arange(-2 * k, 2 * k) + 0.5) * d0
    pts = np.stack(np.meshgrid(*([ax] * dim), indexing="ij"), -1).reshape(-1, dim)
    r2 = np.sum((pts - at) ** 2, axis=1)
    return float(np.sum(np.where(r2 < h * h, 1.0 - r2 / (h * h), 0.0)))


class Grid:
    def __init__(self, dim: int, res: tuple, dx: float, solids=()):
        self.dim, self.dx = dim, dx
        self.res = tuple(int(r) for r in res)
        self.res3 = self.res + (1,) * (3 - dim)
        self.nc = int(np.prod(self.res))
        self.size = np.array(self.res) * dx
        fshape = tuple(r + 1 for r in self.res)
        vec = lambda dt: ti.Vector.ndarray(dim, dt, fshape)  # noqa: E731
        self.u = vec(ti.f32)          # face velocity (m/s), component a on the lower a-face of cell I
        self.u_old = vec(ti.f32)      # face velocity after P2G, for the FLIP increment (Eq. 16)
        self.uw = vec(ti.f32)         # P2G weight sums (kg-weighted sharp kernel, Eq. 11)
        self.valid = vec(ti.i32)      # face has a velocity (from particles, pressure or extrapolation)
        self.valid2 = vec(ti.i32)     # extrapolation's second buffer
        self.w = vec(ti.f32)          # open fraction of each face (1 fluid, 0 solid or domain wall)
        self.cmass = ti.ndarray(ti.f32, self.nc)   # particle mass per cell (full-particle units), Eq. 15
        self.rho = ti.ndarray(ti.f32, self.nc)     # normalised density at cell centres (1 inside)
        self.ctype = ti.ndarray(ti.i32, self.nc)   # SOLID / LIQUID / AIR
        self.solid_cell = ti.ndarray(ti.i32, self.nc)  # cell centre inside a static solid
        self.solid_phi = ti.ndarray(ti.f32, fshape)    # node distance to static colliders (m), > 0 open
        self._rasterise(solids)

    # -- static solids ---------------------------------------------------------------------------
    def _rasterise(self, solids):
        dim, dx, res = self.dim, self.dx, np.array(self.res)
        shapes = [s.shape for s in solids]
        self.has_solids = bool(shapes)  # kernels that test solid_phi compile that test only where there are
        axes = [np.arange(r + 1) * dx for r in res]
        nodes = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)
        # colliders only: the domain walls are planes, clamped exactly in advection (a distance
        # interpolated across a corner reads too small and would push corner particles inward)
        phi = union_sdf(shapes, nodes) if shapes else np.full(len(nodes), 1e3 * dx)
        phi = phi.reshape(tuple(res + 1))
        self.solid_phi.from_numpy(phi.astype(np.float32))
        centres = np.stack(np.meshgrid(*[(np.arange(r) + 0.5) * dx for r in res], indexing="ij"), -1)
        centres = centres.reshape(-1, dim)
        solid_c = (union_sdf(shapes, centres) < 0) if shapes else np.zeros(len(centres), bool)
        # flat order: x fastest
        self.solid_cell.from_numpy(solid_c.reshape(tuple(res)).transpose().reshape(-1).astype(np.int32))
        self.w.from_numpy(self._face_fractions(shapes).astype(np.float32))

    def _face_fractions(self, shapes) -> np.ndarray:
        """Open fraction of each face, from 4 (2D) or 4×4 (3D) samples of the solid distance,
        smoothed over one sample spacing so it varies continuously as a solid moves."""
        dim, dx, res = self.dim, self.dx, self.res
        fshape = tuple(r + 1 for r in res)
        w = np.zeros(fshape + (dim,))
        ns = 4
        sub = (np.arange(ns) + 0.5) / ns
        for a in range(dim):
            idx = np.stack(np.meshgrid(*[np.arange(r + 1) for r in res], indexing="ij"), -1).astype(float)
            valid = np.ones(fshape, bool)
            for b in range(dim):
                if b == a:
                    valid &= (idx[..., b] >= 1) & (idx[..., b] <= res[b] - 1)  # walls closed
                else:
                    valid &= idx[..., b] <= res[b] - 1
            if not shapes:
                w[..., a] = valid
                continue
            acc = np.zeros(fshape)
            others = [b for b in range(dim) if b != a]
            grids = np.meshgrid(*([sub] * len(others)), indexing="ij")
            offs = np.stack([g.reshape(-1) for g in grids], -1)
            flat = idx.reshape(-1, dim)
            for o in offs:
                p = flat * dx
                for j, b in enumerate(others):
                    p[:, b] = (flat[:, b] + o[j]) * dx
                d = union_sdf(shapes, p)
                acc += np.clip(0.5 + d / (dx / ns), 0.0, 1.0).reshape(fshape)
            w[..., a] = np.where(valid, acc / len(offs), 0.0)
        # round-off at a collider face lying on a grid line (1e-14 open) left the face inside it open:
        # the viscous solve then let a film slide there on that face (free slip under a no-slip wall)
        w[w < W_MIN] = 0.0
        return w

    def cell_centres(self) -> np.ndarray:
        """Cell centres in flat order, (nc, dim)."""
        axes = [(np.arange(r) + 0.5) * self.dx for r in self.res]
        g = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
        return g.transpose(tuple(range(self.dim))[::-1] + (self.dim,)).reshape(-1, self.dim)


@ti.kernel
def _classify(cmass: ti.types.ndarray(), rho: ti.types.ndarray(), solid: ti.types.ndarray(),
              ctype: ti.types.ndarray(), full: ti.f32, alpha: ti.f32):
    # Eq. 15: φ_L = α_L·N0·m0 − Σ_cell m_i; liquid where φ_L ≤ 0, which keeps spray out of the solve.
    # Also liquid where the density level set reads ρ ≥ ½ (inside the liquid): a cell that FLIP's
    # shearing particles left nearly empty amid full ones (the 2D dam break's floor row, a few times a
    # second at CFL 3) is not air; as air it took p = 0, the liquid around fell into it and packed to
    # ρ ≈ 2.5, and Σ min(ρ, 1) lost 4 % by T = 3 (0.65 % with this rule; a lone particle's ρ peaks near 0.14)
    for c in cmass:
        t = AIR
        if solid[c] != 0:
            t = SOLID
        elif alpha * full - cmass[c] <= 0.0 or rho[c] >= 0.5:
            t = LIQUID
        ctype[c] = t


def classify(grid, alpha_liquid: float) -> None:
    _classify(grid.cmass, grid.rho, grid.solid_cell, grid.ctype, float(2 ** grid.dim), alpha_liquid)
