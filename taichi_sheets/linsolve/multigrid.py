"""Geometric multigrid V-cycles on a flat level array (one home for the pressure solve and the viscous
solve's preconditioner, SPEC §14).

A level is a box of cells at offset `off` of `res` cells; its operator is a (2d + 1)-point stencil,
    (A x)_c = diag_c·x_c − Σ_a (wlo_c[a]·x_{c−e_a} + wlo_{c+e_a}[a]·x_{c+e_a}),
over the cells typed LIQUID (the unknowns; others hold 0). Restriction is the scaled transpose of
trilinear prolongation, smoothing damped Jacobi with equal sweeps before and after, so a V-cycle is a
fixed symmetric operator, as CG requires (McAdams et al. 2010). All levels live in one flat array, so
kernels compile once, not per level. The caller builds each level's types and stencil.
"""
import taichi as ti

from ..funcs import inside, ivec3, lin, ncells, unlin

LIQUID = 1  # grid.LIQUID: the unknowns


@ti.func
def _apply(dim: ti.template(), off, res, diag: ti.template(), wlo: ti.template(), x: ti.template(), c):
    I = unlin(dim, c, res)
    y = diag[off + c] * x[off + c]
    stride = 1
    for a in ti.static(range(dim)):
        if I[a] >= 1:
            y -= wlo[off + c][a] * x[off + c - stride]
        if I[a] + 1 < res[a]:
            y -= wlo[off + c + stride][a] * x[off + c + stride]
        stride *= res[a]
    return y


@ti.func
def _residual(dim: ti.template(), par: ti.template(), off, res, mtype: ti.template(), diag: ti.template(),
              wlo: ti.template(), x: ti.template(), b: ti.template(), r: ti.template()):
    ti.loop_config(serialize=not par)
    for c in range(ncells(dim, res)):
        r[off + c] = 0.0
        if mtype[off + c] == LIQUID:
            r[off + c] = b[off + c] - _apply(dim, off, res, diag, wlo, x, c)


@ti.func
def _jacobi(dim: ti.template(), par: ti.template(), off, res, mtype: ti.template(), diag: ti.template(),
            x: ti.template(), r: ti.template(), omega, from_zero: ti.template()):
    """x ← x + ω·r/diag (from_zero: x ← ω·r/diag, r holding b)."""
    ti.loop_config(serialize=not par)
    for c in range(ncells(dim, res)):
        i = off + c
        if mtype[i] == LIQUID:
            base = 0.0
            if ti.static(not from_zero):
                base = x[i]
            x[i] = base + omega * r[i] / diag[i]
        else:
            x[i] = 0.0


@ti.kernel
def _mg_down(dim: ti.template(), par: ti.template(), nu: ti.template(), off: ti.i32, res: ivec3, offc: ti.i32,
             resc: ivec3, mtype: ti.types.ndarray(), diag: ti.types.ndarray(), wlo: ti.types.ndarray(),
             x: ti.types.ndarray(), b: ti.types.ndarray(), r: ti.types.ndarray(), omega: ti.f32, scale: ti.f32):
    """Pre-smooth ν damped-Jacobi sweeps from x = 0, then restrict the residual to the coarse level's b."""
    _jacobi(dim, par, off, res, mtype, diag, x, b, omega, True)
    for _ in ti.static(range(nu - 1)):
        _residual(dim, par, off, res, mtype, diag, wlo, x, b, r)
        _jacobi(dim, par, off, res, mtype, diag, x, r, omega, False)
    _residual(dim, par, off, res, mtype, diag, wlo, x, b, r)
    ti.loop_config(serialize=not par)
    for c in range(ncells(dim, resc)):
        J = unlin(dim, c, resc)
        s = 0.0
        if mtype[offc + c] == LIQUID:
            for o in ti.static(ti.grouped(ti.ndrange(*([4] * dim)))):
                I = 2 * J + o - 1
                wgt = 1.0
                for a in ti.static(range(dim)):
                    wgt *= 0.75 if (o[a] == 1 or o[a] == 2) else 0.25
                if inside(dim, I, res):
                    s += wgt * r[off + lin(dim, I, res)]
        b[offc + c] = scale * s


@ti.kernel
def _mg_up(dim: ti.template(), par: ti.template(), nu: ti.template(), off: ti.i32, res: ivec3, offc: ti.i32,
           resc: ivec3, mtype: ti.types.ndarray(), diag: ti.types.ndarray(), wlo: ti.types.ndarray(),
           x: ti.types.ndarray(), b: ti.types.ndarray(), r: ti.types.ndarray(), omega: ti.f32):
    """Add the trilinearly prolonged coarse correction, then post-smooth ν sweeps."""
    ti.loop_config(serialize=not par)
    for c in range(ncells(dim, res)):
        if mtype[off + c] == LIQUID:
            I = unlin(dim, c, res)
            s = 0.0
            for o in ti.static(ti.grouped(ti.ndrange(*([2] * dim)))):
                J = I // 2
                wgt = 1.0
                for a in ti.static(range(dim)):
                    if ti.static(o[a] == 1):
                        J[a] += 1 if I[a] % 2 == 1 else -1
                        wgt *= 0.25
                    else:
                        wgt *= 0.75
                if inside(dim, J, resc):
                    s += wgt * x[offc + lin(dim, J, resc)]
            x[off + c] += s
    for _ in ti.static(range(nu)):
        _residual(dim, par, off, res, mtype, diag, wlo, x, b, r)
        _jacobi(dim, par, off, res, mtype, diag, x, r, omega, False)


@ti.kernel
def _mg_coarsest(dim: ti.template(), off: ti.i32, res: ivec3, mtype: ti.types.ndarray(), diag: ti.types.ndarray(),
                 wlo: ti.types.ndarray(), x: ti.types.ndarray(), b: ti.types.ndarray(), r: ti.types.ndarray(),
                 omega: ti.f32, sweeps: ti.i32):
    """A fixed number of Jacobi sweeps from zero on the (small) coarsest level, in one serial task."""
    n = ncells(dim, res)
    ti.loop_config(serialize=True)
    for it in range(sweeps):
        for c in range(n):
            r[off + c] = 0.0
            if mtype[off + c] == LIQUID:
                r[off + c] = b[off + c]
                if it > 0:
                    r[off + c] -= _apply(dim, off, res, diag, wlo, x, c)
        for c in range(n):
            i = off + c
            if mtype[i] == LIQUID:
                x[i] = (x[i] if it > 0 else 0.0) + omega * r[i] / diag[i]
            else:
                x[i] = 0.0




def vcycle(dim: int, levels, arrays, par, nu: int, omega: float, coarse_sweeps: int) -> None:
    """mx[level 0] ← M⁻¹ mb[level 0]: one symmetric V-cycle over `levels` [(offset, res3), ...]
    (one Jacobi step when there is a single level). `arrays` = (mtype, diag, wlo, mx, mb, mr);
    `par(level)` says whether that level's loops run in parallel."""
    L, scale = len(levels), 4.0 / 2 ** dim
    if L == 1:
        off, res = levels[0]
        _mg_coarsest(dim, off, res, *arrays, 1.0, 1)
        return
    for l in range(L - 1):
        (of, rf), (oc, rc) = levels[l], levels[l + 1]
        _mg_down(dim, par(l), nu, of, rf, oc, rc, *arrays, omega, scale)
    off, res = levels[-1]
    _mg_coarsest(dim, off, res, *arrays, omega, coarse_sweeps)
    for l in range(L - 2, -1, -1):
        (of, rf), (oc, rc) = levels[l], levels[l + 1]
        _mg_up(dim, par(l), nu, of, rf, oc, rc, *arrays, omega)


def hierarchy(res, offset: int = 0, max_levels: int = 12, dim: int = 3) -> tuple[list, int]:
    """Levels [(offset, res3)] halving `res` (rounding up) until a side reaches 4 cells; and the end offset."""
    import numpy as np
    levels, res, off = [], list(res), offset
    while True:
        levels.append((off, tuple(res) + (1,) * (3 - dim)))
        off += int(np.prod(res))
        if len(levels) >= max_levels or min(res) <= 4:
            break
        res = [(r + 1) // 2 for r in res]
    return levels, off
