"""Velocity extrapolation into air (SPEC §1.10): each pass gives every invalid face the mean of its
valid same-component neighbours, so G2P and RK2 advection see a smooth field a few cells out."""
import taichi as ti

from .funcs import ivec3, unit


@ti.func
def _once(dim: ti.template(), u: ti.template(), vin: ti.template(), vout: ti.template(), res):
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


@ti.kernel
def _extrapolate(dim: ti.template(), layers: ti.template(), u: ti.types.ndarray(), v0: ti.types.ndarray(),
                 v1: ti.types.ndarray(), res: ivec3):
    """`layers` passes in one launch (each a loop of its own, so each sees the last one's valid faces),
    the valid flags ping-ponging between v0 and v1."""
    for k in ti.static(range(layers)):
        if ti.static(k % 2 == 0):
            _once(dim, u, v0, v1, res)
        else:
            _once(dim, u, v1, v0, res)


def extrapolate(grid, layers: int) -> None:
    _extrapolate(grid.dim, int(layers), grid.u, grid.valid, grid.valid2, grid.res3)
    if layers % 2 == 1:
        grid.valid, grid.valid2 = grid.valid2, grid.valid
