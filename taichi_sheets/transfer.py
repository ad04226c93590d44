"""Particle→grid (Ando Eq. 11, plus the cell mass of Eq. 15 and the density level set) and
grid→particle (Ando Eq. 16).

P2G is one scatter with a backend-chosen strategy (SPEC §9): on the CPU a two- (or three-) colour
slab scatter over the sorted particles (slabs of cells along the slowest axis, so slabs of one
colour never write the same entry: plain load+store, no float atomics, deterministic); on GPUs
atomics over the sorted particles.
"""

import math

import taichi as ti

from .funcs import cell_of, ivec3, lin, ncells, sample_velocity, sample_velocity_gradient, w_sharp

STENCIL_REACH = 2       # cells a particle's writes reach along the slab axis (faces and centres)
SURFACE_RHO = 0.95      # a cell whose B-spline density is below this lies within ~1 cell of the surface


@ti.func
def _acc_face(u: ti.template(), I, a: ti.template(), val, atomic: ti.template()):
    if ti.static(atomic):
        ti.atomic_add(u[I][a], val)
    else:
        u[I][a] = u[I][a] + val


@ti.func
def _acc_cell(arr: ti.template(), c, val, atomic: ti.template()):
    if ti.static(atomic):
        ti.atomic_add(arr[c], val)
    else:
        arr[c] = arr[c] + val


@ti.func
def _face(dim: ti.template(), atomic: ti.template(), affine: ti.template(), a: ti.template(), I, r, r2, vp, cp,
          mp, h, u: ti.template(), uw: ti.template()):
    if r2 < h * h:
        wgt = mp * w_sharp(r2, h)
        va = vp[a]
        if ti.static(affine):  # APIC (Jiang et al. 2015): the particle's local linear field at the face
            for b in ti.static(range(dim)):
                va += cp[a, b] * r[b]
        _acc_face(u, I, a, wgt * va, atomic)
        _acc_face(uw, I, a, wgt, atomic)


@ti.func
def _faces(dim: ti.template(), atomic: ti.template(), affine: ti.template(), xp, vp, cp, mp, h, dx, res,
           u: ti.template(), uw: ti.template()):
    """Eq. 11's sharp kernel of support h on the faces it reaches. Loops, not an unrolled stencil:
    the unrolled 3D P2G (3·3³ face blocks and 2³·3³ density blocks) took 312 s to compile on a
    fresh cache, these loops 4.8 s, for P2G 8 % slower (244 vs 226 ms, 439 k particles, 64³). The
    loops' bounds are clamped to the grid's faces and the squared distance is summed axis by axis
    as the loops nest, so the innermost face does one subtraction and no bounds test: P2G 1.16×
    faster on the adaptive drop at 48³ (122 k particles, 105 vs 122 ms), 1.1–1.2× with unit particles
    only (274 k: 117 vs 137 ms; the crown at 32: 6.2 vs 6.9 ms), the grids bit for bit."""
    hc = h / dx
    for a in ti.static(range(dim)):
        g = xp / dx - 0.5
        g[a] += 0.5
        lo = ti.Vector([0] * dim)
        hi = ti.Vector([0] * dim)
        for b in ti.static(range(dim)):
            lo[b] = ti.max(ti.cast(ti.ceil(g[b] - hc), ti.i32), 0)
            hi[b] = ti.min(ti.cast(ti.floor(g[b] + hc), ti.i32), res[b] - 1 + (1 if b == a else 0))
        if ti.static(dim == 2):
            for i in range(lo[0], hi[0] + 1):
                r0 = (i - g[0]) * dx
                for j in range(lo[1], hi[1] + 1):
                    r1 = (j - g[1]) * dx
                    _face(dim, atomic, affine, a, ti.Vector([i, j]), ti.Vector([r0, r1]), r0 * r0 + r1 * r1, vp,
                          cp, mp, h, u, uw)
        else:
            for i in range(lo[0], hi[0] + 1):
                r0 = (i - g[0]) * dx
                for j in range(lo[1], hi[1] + 1):
                    r1 = (j - g[1]) * dx
                    s01 = r0 * r0 + r1 * r1
                    for k in range(lo[2], hi[2] + 1):
                        r2 = (k - g[2]) * dx
                        _face(dim, atomic, affine, a, ti.Vector([i, j, k]), ti.Vector([r0, r1, r2]), s01 + r2 * r2,
                              vp, cp, mp, h, u, uw)


@ti.func
def _spread_mass(dim: ti.template(), atomic: ti.template(), SC: ti.template(), xp, mp, r, dx, res,
                 cmass: ti.template()):
    """Eq. 15's cell mass of a merged particle, spread over the cube of half-width r around it
    (overlap fractions per axis; mass beyond a wall stays in the wall's cell): a level-8 particle
    holds a whole cell's mass, and a point deposit (or one over the cell-sized cube it stands for)
    would leave cells between irregularly spaced merged particles nearly empty: air in the solve."""
    base = ti.Vector([0] * dim)
    for b in ti.static(range(dim)):
        base[b] = ti.cast(ti.floor((xp[b] - r) / dx), ti.i32)
    for o in range(SC ** dim):
        I = base
        wgt = mp
        q = o
        for b in ti.static(range(dim)):
            I[b] += q % SC
            q = q // SC
            lo = ti.max(I[b] * dx, xp[b] - r)
            hi = ti.min((I[b] + 1) * dx, xp[b] + r)
            wgt *= ti.max(hi - lo, 0.0) / (2.0 * r)
            I[b] = ti.min(ti.max(I[b], 0), res[b] - 1)
        if wgt > 0.0:
            _acc_cell(cmass, lin(dim, I, res), wgt, atomic)


@ti.func
def _scatter(dim: ti.template(), atomic: ti.template(), merged: ti.template(), SC: ti.template(),
             affine: ti.template(), p, x: ti.template(), v: ti.template(), af: ti.template(), m: ti.template(),
             lvl: ti.template(), dx, res, support, rho_scale, u: ti.template(), uw: ti.template(),
             cmass: ti.template(), rho: ti.template()):
    xp, vp, mp = x[p], v[p], m[p]
    cp = af[p] if ti.static(affine) else ti.Matrix.zero(ti.f32, dim, dim)
    ell = 1
    if ti.static(merged):  # adaptive sampling (SPEC §3): levels above 1
        ell = lvl[p]
    if ell <= 1:
        _faces(dim, atomic, affine, xp, vp, cp, mp, support * dx, dx, res, u, uw)
        _acc_cell(cmass, lin(dim, cell_of(dim, xp, dx, res), res), mp, atomic)  # Eq. 15 counts the mass inside each cell
    else:
        # Eq. 11: support 1.4·Δx·ℓ^(1/d) (radius scales with the particle's level)
        lf = ti.pow(ti.cast(ell, ti.f32), 1.0 / dim)
        _faces(dim, atomic, affine, xp, vp, cp, mp, support * dx * lf, dx, res, u, uw)
        _spread_mass(dim, atomic, SC, xp, mp, 0.5 * dx * lf, dx, res, cmass)
    # Density level set at cell centres: quadratic B-spline weights (separable, 3 cells per axis;
    # a full lattice sums to exactly N0, and a flat half-space reads exactly ½ at its edge, like the
    # wider Eq. 12 kernel at a quarter of the cost)
    _bspline(dim, atomic, xp, mp * rho_scale, dx, res, rho)


@ti.func
def _bspline(dim: ti.template(), atomic: ti.template(), xp, mw, dx, res, rho: ti.template()):
    """The density level set's quadratic B-spline of weight mw at xp; mirror images across the
    domain walls make a wall read as liquid continuing, so a tank at rest keeps a flat, exact surface."""
    H = 1.5 * dx
    for mask in ti.static(range(2 ** dim)):
        y = ti.Vector([xp[b] for b in ti.static(range(dim))])
        use = True
        for b in ti.static(range(dim)):
            if ti.static((mask >> b) & 1):
                L = res[b] * dx
                if xp[b] < H:
                    y[b] = -xp[b]
                elif xp[b] > L - H:
                    y[b] = 2.0 * L - xp[b]
                else:
                    use = False
        if use:
            g = y / dx - 0.5
            base = ti.cast(ti.floor(g + 0.5), ti.i32) - 1
            fx = g - base
            W = ti.Matrix.zero(ti.f32, dim, 3)  # the three weights along each axis, once, not per cell
            lo = ti.Vector([0] * dim)
            hi = ti.Vector([0] * dim)
            for b in ti.static(range(dim)):
                f = fx[b]
                W[b, 0] = 0.5 * (1.5 - f) ** 2
                W[b, 1] = 0.75 - (f - 1.0) ** 2
                W[b, 2] = 0.5 * (f - 0.5) ** 2
                lo[b] = ti.max(-base[b], 0)             # the cells inside the grid
                hi[b] = ti.min(res[b] - 1 - base[b], 2)
            if ti.static(dim == 2):
                for k1 in range(lo[1], hi[1] + 1):
                    for k0 in range(lo[0], hi[0] + 1):
                        c = lin(dim, base + ti.Vector([k0, k1]), res)
                        _acc_cell(rho, c, mw * W[0, k0] * W[1, k1], atomic)
            else:
                for k2 in range(lo[2], hi[2] + 1):
                    for k1 in range(lo[1], hi[1] + 1):
                        for k0 in range(lo[0], hi[0] + 1):  # the old order of the products: bit for bit
                            c = lin(dim, base + ti.Vector([k0, k1, k2]), res)
                            _acc_cell(rho, c, mw * W[0, k0] * W[1, k1] * W[2, k2], atomic)


@ti.kernel
def _clear(u: ti.types.ndarray(), uw: ti.types.ndarray(), cmass: ti.types.ndarray(), rho: ti.types.ndarray()):
    for I in ti.grouped(u):
        u[I] = ti.zero(u[I])
        uw[I] = ti.zero(uw[I])
    for c in cmass:
        cmass[c] = 0.0
        rho[c] = 0.0


@ti.kernel
def _p2g(dim: ti.template(), atomic: ti.template(), merged: ti.template(), SC: ti.template(),
         affine: ti.template(), x: ti.types.ndarray(), v: ti.types.ndarray(), af: ti.types.ndarray(),
         m: ti.types.ndarray(), lvl: ti.types.ndarray(), n: ti.i32,
         start: ti.types.ndarray(), res: ivec3, dx: ti.f32, support: ti.f32, rho_scale: ti.f32,
         slab: ti.i32, colour: ti.i32, ncol: ti.i32, u: ti.types.ndarray(), uw: ti.types.ndarray(),
         cmass: ti.types.ndarray(), rho: ti.types.ndarray()):
    if ti.static(atomic):
        for p in range(n):
            _scatter(dim, atomic, merged, SC, affine, p, x, v, af, m, lvl, dx, res, support, rho_scale, u, uw,
                     cmass, rho)
    else:
        nk = res[dim - 1]
        plane = ncells(dim, res) // nk
        ns = (nk + slab - 1) // slab
        for k in range((ns - colour + ncol - 1) // ncol):
            s = ncol * k + colour
            c0 = s * slab * plane
            c1 = ti.min((s + 1) * slab, nk) * plane
            for p in range(start[c0], start[c1]):
                _scatter(dim, atomic, merged, SC, affine, p, x, v, af, m, lvl, dx, res, support, rho_scale, u, uw,
                         cmass, rho)


@ti.kernel
def _p2g_tail(dim: ti.template(), merged: ti.template(), SC: ti.template(), affine: ti.template(),
              x: ti.types.ndarray(), v: ti.types.ndarray(), af: ti.types.ndarray(), m: ti.types.ndarray(),
              lvl: ti.types.ndarray(), n0: ti.i32, n: ti.i32, res: ivec3, dx: ti.f32, support: ti.f32,
              rho_scale: ti.f32, u: ti.types.ndarray(), uw: ti.types.ndarray(), cmass: ti.types.ndarray(),
              rho: ti.types.ndarray()):
    """The particles appended after the sort (sheet insertions, a few hundred): one serial pass
    after both colours, so it races with nothing."""
    ti.loop_config(serialize=True)
    for p in range(n0, n):
        _scatter(dim, False, merged, SC, affine, p, x, v, af, m, lvl, dx, res, support, rho_scale, u, uw, cmass,
                 rho)


@ti.kernel
def _finish(dim: ti.template(), u: ti.types.ndarray(), uw: ti.types.ndarray(), w: ti.types.ndarray(),
            valid: ti.types.ndarray()):
    """Divide by the weight sums; faces no particle reaches wait for extrapolation; closed faces
    carry the solid's velocity (static: 0)."""
    for I in ti.grouped(u):
        for a in ti.static(range(dim)):
            if w[I][a] <= 0.0:
                u[I][a] = 0.0
                valid[I][a] = 1
            elif uw[I][a] > 0.0:
                u[I][a] = u[I][a] / uw[I][a]
                valid[I][a] = 1
            else:
                u[I][a] = 0.0
                valid[I][a] = 0


@ti.kernel
def _g2p(dim: ti.template(), affine: ti.template(), x: ti.types.ndarray(), v: ti.types.ndarray(),
         af: ti.types.ndarray(), n: ti.i32, u: ti.types.ndarray(), u_old: ti.types.ndarray(), dx: ti.f32, res: ivec3,
         alpha: ti.f32, rho: ti.types.ndarray(), alpha_surface: ti.f32):
    for p in range(n):
        un = sample_velocity(dim, u, x[p], dx, res)
        uo = sample_velocity(dim, u_old, x[p], dx, res)
        a = alpha
        if alpha_surface != alpha:
            if rho[lin(dim, cell_of(dim, x[p], dx, res), res)] < SURFACE_RHO:
                a = alpha_surface
        # Eq. 16: u_p ← α(u_p + Δu_grid) + (1 − α)·u_grid
        v[p] = a * (v[p] + un - uo) + (1.0 - a) * un
        if ti.static(affine):
            af[p] = sample_velocity_gradient(dim, u, x[p], dx, res)


def stencil(support: float, level_max: int, dim: int) -> int:
    """Face indices a particle's sharp kernel can reach along one axis."""
    return int(math.floor(2.0 * support * level_max ** (1.0 / dim))) + 1


def spread_cells(level_max: int, dim: int) -> int:
    """Cells per axis the cube of a merged particle's mass (side 2r, r = ½Δx·ℓ^(1/d)) can touch."""
    return 2 * int(math.ceil(0.5 * level_max ** (1.0 / dim) - 1e-6)) + 1


def p2g(p, cells, grid, support: float, atomic: bool, level_max: int = 1, affine: bool = False) -> None:
    """Eq. 11 on every face, cell masses (Eq. 15) and the density level set; faces left without a
    particle are marked invalid for extrapolation.

    `cells` bins the first `cells.n_sorted` particles; the rest were appended since and are
    scattered after them. Where a stage declared that binned particles moved (the position
    correction: at most one particle radius, ≤ Δx up to ℓ = 8) they may lie a cell outside their
    bins, so the slabs widen by a cell on each side: the sheet stage then needs no second sort.
    `cells.check` measures both that and that no level exceeds `level_max`, the stencil's."""
    dim = grid.dim
    moved = cells.reach() > 0
    cells.check(p, (1 << 30) if atomic else int(moved), level_max, "P2G")
    n_sorted = cells.n_sorted
    S, merged = stencil(support, level_max, dim), level_max > 1
    SC = spread_cells(level_max, dim)
    reach = max(STENCIL_REACH, (S + 1) // 2) + (1 if moved else 0)
    # slabs of one colour lie (ncol − 1)·slab ≥ 2·reach cells apart, so they never write the same
    # entry. Moved particles reach a cell further: three colours of narrower slabs then keep
    # ~7 slabs per colour at 64 cells (two colours of 7-cell slabs left 5, and the slab holding
    # a splash's centre made one thread wait for the other)
    ncol, slab = (3, reach) if moved else (2, 2 * reach + 1)
    _clear(grid.u, grid.uw, grid.cmass, grid.rho)
    args = (p.x, p.v, p.c, p.m, p.level, p.n, cells.start, grid.res3, grid.dx, support,
            1.0 / 2 ** dim, slab)  # N0 = 2^d particles per full cell
    outs = (grid.u, grid.uw, grid.cmass, grid.rho)
    if atomic:
        _p2g(dim, True, merged, SC, affine, *args, -1, 1, *outs)
    else:
        for colour in range(ncol):
            _p2g(dim, False, merged, SC, affine, *args, colour, ncol, *outs)
        if p.n > n_sorted:
            _p2g_tail(dim, merged, SC, affine, p.x, p.v, p.c, p.m, p.level, n_sorted, p.n, grid.res3, grid.dx, support,
                      1.0 / 2 ** dim, *outs)
    _finish(dim, grid.u, grid.uw, grid.w, grid.valid)


def g2p(p, grid, alpha: float, alpha_surface: float | None = None, affine: bool = False) -> None:
    """Eq. 16; particles in cells within about a cell of the surface (ρ < SURFACE_RHO) take
    `alpha_surface` instead (surface tension acts on FLIP's particle noise there). `affine`: APIC
    (Jiang et al. 2015): each particle also takes the grid velocity's gradient at it, and P2G
    deposits v_p + C_p·(x_face − x_p): the PIC part of Eq. 16 then keeps the linear part of the
    flow (a rotation, a wave's strain) that a plain PIC transfer averages away."""
    _g2p(grid.dim, affine, p.x, p.v, p.c, p.n, grid.u, grid.u_old, grid.dx, grid.res3, alpha, grid.rho,
         alpha if alpha_surface is None else alpha_surface)
