"""Shared @ti.func helpers: the two SPH kernels of SPEC §1 and the grid's index maps.

Cell arrays are flat (x fastest, the last axis slowest: the cell sort's order); face arrays are
(res + 1)-shaped vector arrays whose component a at index I is the face on the lower side of
cell I along a, at x_a = I_a·Δx and x_b = (I_b + ½)·Δx (b ≠ a).
"""
import taichi as ti

ivec3 = ti.types.vector(3, ti.i32)


@ti.func
def w_sharp(r2, h):
    """SPEC §1: h²/max(r², ε) − 1 inside h (ε = 1e-5·h²); resamples so that u(x_i) ≈ u_i."""
    w = 0.0
    if r2 < h * h:
        w = h * h / ti.max(r2, 1e-5 * h * h) - 1.0
    return w


@ti.func
def w_smooth(r2, h):
    """SPEC §1: 1 − r²/h² inside h; averages (density, covariance, springs)."""
    w = 0.0
    if r2 < h * h:
        w = 1.0 - r2 / (h * h)
    return w


@ti.func
def lin(dim: ti.template(), I, res):
    """Flat index of cell I in a grid of `res` cells (ivec3, unused axes 1)."""
    c = I[0]
    if ti.static(dim >= 2):
        c += res[0] * I[1]
    if ti.static(dim == 3):
        c += res[0] * res[1] * I[2]
    return c


@ti.func
def unlin(dim: ti.template(), c, res):
    I = ti.Vector([0] * dim)
    I[0] = c % res[0]
    if ti.static(dim == 2):
        I[1] = c // res[0]
    if ti.static(dim == 3):
        I[1] = (c // res[0]) % res[1]
        I[2] = c // (res[0] * res[1])
    return I


@ti.func
def inside(dim: ti.template(), I, res):
    ok = True
    for a in ti.static(range(dim)):
        if I[a] < 0 or I[a] >= res[a]:
            ok = False
    return ok


@ti.func
def ncells(dim: ti.template(), res):
    n = res[0]
    for a in ti.static(range(1, dim)):
        n *= res[a]
    return n


@ti.func
def unit(dim: ti.template(), a):
    e = ti.Vector([0] * dim)
    e[a] = 1
    return e


@ti.func
def sample_faces(dim: ti.template(), u: ti.template(), a: ti.template(), x, dx, res):
    """Multilinear interpolation of face component a at position x (m)."""
    g = x / dx - 0.5
    g[a] += 0.5
    base = ti.Vector([0] * dim)
    f = ti.Vector([0.0] * dim)
    for b in ti.static(range(dim)):
        hi = res[b] - 1 + (1 if b == a else 0)  # last face index along b
        gb = ti.min(ti.max(g[b], 0.0), ti.cast(hi, ti.f32))
        base[b] = ti.min(ti.cast(ti.floor(gb), ti.i32), hi - 1)
        f[b] = gb - base[b]
    s = 0.0
    for o in ti.static(ti.grouped(ti.ndrange(*([2] * dim)))):
        wgt = 1.0
        for b in ti.static(range(dim)):
            wgt *= f[b] if o[b] == 1 else 1.0 - f[b]
        s += wgt * u[base + o][a]
    return s


@ti.func
def sample_velocity(dim: ti.template(), u: ti.template(), x, dx, res):
    v = ti.Vector([0.0] * dim)
    for a in ti.static(range(dim)):
        v[a] = sample_faces(dim, u, a, x, dx, res)
    return v


@ti.func
def sample_nodes(dim: ti.template(), phi: ti.template(), x, dx, res):
    """Multilinear interpolation of a node field (shape res + 1) at x; returns value and gradient."""
    g = x / dx
    base = ti.Vector([0] * dim)
    f = ti.Vector([0.0] * dim)
    for b in ti.static(range(dim)):
        gb = ti.min(ti.max(g[b], 0.0), ti.cast(res[b], ti.f32))
        base[b] = ti.min(ti.cast(ti.floor(gb), ti.i32), res[b] - 1)
        f[b] = gb - base[b]
    val = 0.0
    grad = ti.Vector([0.0] * dim)
    for o in ti.static(ti.grouped(ti.ndrange(*([2] * dim)))):
        wgt = 1.0
        for b in ti.static(range(dim)):
            wgt *= f[b] if o[b] == 1 else 1.0 - f[b]
        pv = phi[base + o]
        val += wgt * pv
        for c in ti.static(range(dim)):
            dw = 1.0 / dx
            for b in ti.static(range(dim)):
                if b != c:
                    dw *= f[b] if o[b] == 1 else 1.0 - f[b]
            grad[c] += (dw if o[c] == 1 else -dw) * pv
    return val, grad
