"""Velocity extrapolation into air (SPEC §1.10): each pass gives every invalid face the mean of its
valid same-component neighbours, so G2P and RK2 advection see a smooth field a few cells out."""
import taichi as ti

from .funcs import ivec3, unit


@ti.kernel
def _extrapolate_once(dim: ti.template(), u: ti.types.ndarray(), vin: ti.types.ndarray(),
                      vout: ti.types.ndarray(), res: ivec3):
    # Only invalid faces are written and only valid ones read, so the update can be in place.
    for I in ti.grouped(u):
        for a in ti.static(range(dim)):
            vout[I][a] = vin[I][a]
            if vin[I][a] == 0:
                s = 0.0
                k = 0
                for b in ti.static(range(dim)):
                    e = unit(dim, b)
                    for sgn in ti.static((-1, 1)):
                        J = I + sgn * e
                        ok = J[b] >= 0 and J[b] <= res[b] - (0 if b == a else 1)
                        if ok:
                            if vin[J][a] == 1:
                                s += u[J][a]
                                k += 1
                if k > 0:
                    u[I][a] = s / k
                    vout[I][a] = 1


def extrapolate(grid, layers: int) -> None:
    for _ in range(layers):
        _extrapolate_once(grid.dim, grid.u, grid.valid, grid.valid2, grid.res3)
        grid.valid, grid.valid2 = grid.valid2, grid.valid
