"""Per-particle density (Ando Eq. 12): ρ_i = Σ_j m_j W_smooth(|x_j − x_i|, 4·d0) / ρ_full, gathered
over the cell-sorted neighbours; a filled interior reads ≈ 1. The thin-sheet and adaptive stages
read it (ρ ≤ α_∂Ω marks the surface)."""
import numpy as np
import taichi as ti

from .funcs import inside, ivec3, lin, w_smooth
from .grid import full_lattice_density


@ti.kernel
def _density(dim: ti.template(), x: ti.types.ndarray(), m: ti.types.ndarray(), n: ti.i32,
             start: ti.types.ndarray(), res: ivec3, dx: ti.f32, h: ti.f32, inv_full: ti.f32,
             rho: ti.types.ndarray()):
    for i in range(n):
        xi = x[i]
        I = ti.Vector([0] * dim)
        for a in ti.static(range(dim)):
            I[a] = ti.cast(ti.floor(xi[a] / dx), ti.i32)
        s = 0.0
        for o in ti.grouped(ti.ndrange(*([(-2, 3)] * dim))):  # h = 2Δx: two cells each way
            J = I + o
            if inside(dim, J, res):
                c = lin(dim, J, res)
                for j in range(start[c], start[c + 1]):
                    s += m[j] * w_smooth((x[j] - xi).norm_sqr(), h)
        rho[i] = s * inv_full


class Density:
    def __init__(self, dim: int, dx: float):
        self.dim, self.dx = dim, dx
        self.h = 2.0 * dx  # 4·d0
        self.full = full_lattice_density(dim, dx, np.full(dim, 0.25 * dx), self.h)  # at a lattice site
        self.rho = None

    def compute(self, p, cells, grid):
        if self.rho is None or self.rho.shape[0] < p.capacity:
            self.rho = ti.ndarray(ti.f32, p.capacity)
        _density(self.dim, p.x, p.m, p.n, cells.start, grid.res3, self.dx, self.h, 1.0 / self.full, self.rho)
        return self.rho
