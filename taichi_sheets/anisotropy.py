"""Density and anisotropy of the particle distribution (SPEC §1.3–1.4): Ando Eq. 12 (density) and
Eq. 17–20 (weighted mean, covariance, its eigen-decomposition, the SURFACE and THIN flags), on the
shared cell sort.

Two implementations of one definition. `Anisotropy.analyse` is the fast tier the solver runs: a
coarse cell density clears the interior without a gather, likely-surface particles take density and
moments in one fused pass, the band between shares 4-particle gathers, walls' images are compiled
into separate copies of the loop. `Anisotropy.reference` is the plain one, the tests' oracle: every
particle against every other (O(n²), no sort, no skip), each set of walls within h mirroring every
particle once. Both are deterministic (integer atomics only).
"""
import numpy as np
import taichi as ti

from .funcs import ivec3, lin, row_span, row_span_union, rows_begin, rows_begin_union, sym_eig
from .grid import full_lattice_density
from .particles import INSERTED, SURFACE, THIN, TRANSIENT

SKIP_COARSE = 0.8      # coarse density above which a particle is interior (see _coarse_density)
LIKELY_SURFACE = 0.65  # below it a particle is almost surely surface: one fused gather (see _density)
BRUTE_CANDIDATES = 1024  # up to this many insertion candidates, thinning skips their sort (see _thin_round)


@ti.func
def _blur(dim: ti.template(), ax: ti.template(), src: ti.template(), dst: ti.template(), res, scale):
    """One axis of the separable 5-tap kernel (1 − (o/2.5)²), cells mirrored at the walls. Nested
    loops over the last axis, then the others (no division per cell: unlin's cost more than the taps)."""
    stride = 1
    for a in ti.static(range(ax)):
        stride *= res[a]
    n = res[ax]
    nx = res[0]
    ny = res[1] if ti.static(dim == 3) else 1
    for kz in range(res[dim - 1]):
        for ky in range(ny):
            row = (kz * ny + ky) * nx if ti.static(dim == 3) else kz * nx
            for kx in range(nx):
                c = row + kx
                k = kx
                if ti.static(ax == dim - 1):
                    k = kz
                elif ti.static(ax == 1):
                    k = ky
                s = 0.0
                for o in ti.static(range(-2, 3)):
                    q = k + o
                    q = ti.select(q < 0, -1 - q, q)
                    q = ti.select(q >= n, 2 * n - 1 - q, q)
                    s += (1.0 - (o / 2.5) ** 2) * ti.cast(src[c + (q - k) * stride], ti.f32)
                dst[c] = s * scale


@ti.kernel
def _coarse_density(dim: ti.template(), count: ti.types.ndarray(), res: ivec3, nc: ti.i32, inv_full: ti.f32,
                    a: ti.types.ndarray(), b: ti.types.ndarray()):
    """A cheap cell-level stand-in for Eq. 12: particle counts convolved with a separable
    5-tap kernel, cells mirrored at the domain walls, normalised so a full lattice reads 1 (the
    result in `a` in 3D, in `b` in 2D). Particles whose cell reads ≥ SKIP_COARSE are interior (ρ > α_∂Ω,
    checked by a test on splash frames), so their exact gather is skipped: the cost of the stage
    then follows the surface, not the volume."""
    _blur(dim, 0, count, a, res, 1.0)
    if ti.static(dim == 2):
        _blur(dim, 1, a, b, res, inv_full)
    else:
        _blur(dim, 1, a, b, res, 1.0)
        _blur(dim, 2, b, a, res, inv_full)


@ti.func
def _coarse_at(dim: ti.template(), coarse: ti.template(), xp, dx, res):
    """Multilinear interpolation of the cell-centred coarse density at xp."""
    g = xp / dx - 0.5
    base = ti.Vector([0] * dim)
    f = ti.Vector([0.0] * dim)
    for a in ti.static(range(dim)):
        ga = ti.min(ti.max(g[a], 0.0), ti.cast(res[a] - 1, ti.f32))
        base[a] = ti.min(ti.cast(ti.floor(ga), ti.i32), ti.max(res[a] - 2, 0))
        f[a] = ga - base[a]
    s = 0.0
    for o in ti.static(ti.grouped(ti.ndrange(*([2] * dim)))):
        w = 1.0
        for a in ti.static(range(dim)):
            w *= f[a] if o[a] == 1 else 1.0 - f[a]
        s += w * coarse[lin(dim, base + o, res)]
    return s


@ti.func
def _near_walls(dim: ti.template(), xi, h, L):
    """Bit a set when a domain wall lies within h along axis a, and that wall's coordinate."""
    near_walls = 0
    wall = ti.Vector([0.0] * dim)
    for a in ti.static(range(dim)):
        if xi[a] < h:
            near_walls |= 1 << a
        elif xi[a] > L[a] - h:
            near_walls |= 1 << a
            wall[a] = L[a]
    return near_walls, wall


@ti.func
def _row_reaches_wall(dim: ti.template(), ra, rb, u, wall, reach, dx):
    """Whether the row of cells (·, ra, rb) comes within `reach` of the wall along the axis in u
    (one axis): only such rows hold particles whose images can lie within h of the centre
    (an image is as far from the centre as the particle and the centre are from the wall,
    together). A wall across the rows (axis 0) is near every row."""
    near = u[0] > 0.0
    for a in ti.static(range(1, dim)):
        r = ra if ti.static(a == 1) else rb
        dist = ti.max(ti.max(r * dx - wall[a], wall[a] - (r + 1) * dx), 0.0)
        near = near or (u[a] > 0.0 and dist < reach)
    return near


@ti.func
def _mirrored(dim: ti.template(), mask: ti.template(), d, xj, xi, wall):
    """Offset from x_i of x_j's image across the walls of the axes in `mask` (wall[a]: the plane's
    coordinate, 0 or L_a), from the direct offset d = x_j − x_i."""
    for a in ti.static(range(dim)):
        if ti.static((mask >> a) & 1):
            d[a] = 2.0 * wall[a] - xj[a] - xi[a]
    return d


@ti.func
def _accumulate(dim: ti.template(), w, d, sw: ti.template(), swd: ti.template(), swdd: ti.template()):
    """Σ w, Σ w d and the upper triangle of Σ w d dᵀ (13 % faster than the full outer product)."""
    sw += w
    wd = w * d
    swd += wd
    for a in ti.static(range(dim)):
        for b in ti.static(range(a, dim)):
            swdd[a, b] += wd[a] * d[b]


@ti.func
def _gather(dim: ti.template(), mirror: ti.template(), nearest: ti.template(), moments: ti.template(),
            x: ti.template(), m: ti.template(), i, xi, h, near_walls, wall, dx, res, start: ti.template()):
    """One pass over the neighbours within h: Σ m_j W (Eq. 12); with `moments` Σ W, Σ W d,
    Σ W d dᵀ over the neighbours with mass, d = x_j − x_i (Eq. 17–18); with `nearest` the closest
    j ≠ i with mass; with `mirror` the neighbours' images across the nearby walls count too (they
    lie inside the direct ball, so the same pass finds them): 1 for one wall (one image, no
    branch), 2 for an edge or a corner (the images across each set of walls). The flags are
    static: each call site compiles only the work it needs. Weights are branch-free,
    max(1 − r²/h², 0): about 60 % of the particles a gather visits lie outside the ball, in no
    predictable order, and a mispredicted branch per pair cost more than the arithmetic (a loop
    with no branch and no store runs about twice as fast per particle visited)."""
    inv_h2 = 1.0 / (h * h)
    srho = 0.0
    sw = 0.0
    swd = ti.Vector([0.0] * dim)
    swdd = ti.Matrix.zero(ti.f32, dim, dim)
    best, best_d2 = -1, 1e30
    u = ti.Vector([ti.cast((near_walls >> a) & 1, ti.f32) for a in ti.static(range(dim))])
    reach = h - (u * ti.abs(xi - wall)).sum()  # one wall: how far beyond it images can still count
    lo, hi = rows_begin(dim, xi, h, dx, res)
    for ra in range(lo[0], hi[0] + 1):
        for rb in range(lo[1], hi[1] + 1):
            p0, p1 = row_span(dim, ra, rb, xi, h, dx, res, start)
            img = True
            if ti.static(mirror == 1):
                img = _row_reaches_wall(dim, ra, rb, u, wall, reach, dx)
            for j in range(p0, p1):
                xj = x[j]
                mj = m[j]
                d = xj - xi
                r2 = d.norm_sqr()
                w = ti.max(1.0 - r2 * inv_h2, 0.0)
                srho += mj * w
                if ti.static(moments):
                    _accumulate(dim, ti.select(mj > 0.0, w, 0.0), d, sw, swd, swdd)
                if ti.static(nearest):
                    if r2 < best_d2 and j != i and mj > 0.0:
                        best, best_d2 = j, r2
                if ti.static(mirror == 1):  # one wall: its image, branch-free (u: its axis)
                    if img:
                        e = d + u * (2.0 * wall - xj - xi - d)
                        we = ti.max(1.0 - e.norm_sqr() * inv_h2, 0.0)
                        srho += mj * we
                        if ti.static(moments):
                            _accumulate(dim, ti.select(mj > 0.0, we, 0.0), e, sw, swd, swdd)
                if ti.static(mirror == 2):  # an edge or a corner: every wall set's image
                    for mask in ti.static(range(1, 2 ** dim)):
                        if (near_walls & mask) == mask:
                            e = _mirrored(dim, mask, d, xj, xi, wall)
                            we = ti.max(1.0 - e.norm_sqr() * inv_h2, 0.0)
                            srho += mj * we
                            if ti.static(moments):
                                _accumulate(dim, ti.select(mj > 0.0, we, 0.0), e, sw, swd, swdd)
    for a in ti.static(range(dim)):  # the lower triangle from the upper
        for b in ti.static(range(a)):
            swdd[a, b] = swdd[b, a]
    return srho, sw, swd, swdd, best, best_d2


@ti.func
def _gather_walls(dim: ti.template(), nearest: ti.template(), moments: ti.template(), x: ti.template(),
                  m: ti.template(), i, xi, h, L, dx, res, start: ti.template()):
    """`_gather` with the wall images compiled into separate copies of the loop: none (most
    particles), one wall (a film on the floor), or an edge or corner."""
    near_walls, wall = _near_walls(dim, xi, h, L)
    srho, sw, swd, swdd = 0.0, 0.0, ti.Vector([0.0] * dim), ti.Matrix.zero(ti.f32, dim, dim)
    best, best_d2 = -1, 1e30
    if near_walls == 0:
        srho, sw, swd, swdd, best, best_d2 = _gather(dim, 0, nearest, moments, x, m, i, xi, h, near_walls,
                                                     wall, dx, res, start)
    elif (near_walls & (near_walls - 1)) == 0:
        srho, sw, swd, swdd, best, best_d2 = _gather(dim, 1, nearest, moments, x, m, i, xi, h, near_walls,
                                                     wall, dx, res, start)
    else:
        srho, sw, swd, swdd, best, best_d2 = _gather(dim, 2, nearest, moments, x, m, i, xi, h, near_walls,
                                                     wall, dx, res, start)
    return srho, sw, swd, swdd, best, best_d2


@ti.func
def _shape(dim: ti.template(), i, sw, swd, swdd, beta_thin, fl: ti.template(), stretch: ti.template(),
           axes: ti.template(), nrm: ti.template(), stats: ti.template()):
    """Eq. 17–20 from the sums: mean offset, covariance about the mean, its eigen-decomposition,
    the outward normal, the SURFACE and THIN flags."""
    mean = swd / sw                                   # x̄_i − x_i (Eq. 17)
    C = swdd / sw - mean.outer_product(mean)          # Eq. 18, about x̄_i
    ev, V = sym_eig(dim, C)                           # Eq. 19
    s1 = ti.max(ev[0], 1e-20)
    st = ti.Vector([1.0] * dim)
    for a in ti.static(range(dim)):
        st[a] = ti.max(ev[a], 0.0) / s1
    stretch[i] = st
    axes[i] = V
    nrm[i] = (-mean).normalized(1e-20)                # outward: away from x̄_i
    f = fl[i] | SURFACE
    if st[dim - 1] <= beta_thin:                      # Eq. 20
        f |= THIN
        ti.atomic_add(stats[0], 1)
    fl[i] = f


@ti.kernel
def _density(dim: ti.template(), x: ti.types.ndarray(), m: ti.types.ndarray(), lvl: ti.types.ndarray(),
             fl: ti.types.ndarray(), stretch: ti.types.ndarray(), axes: ti.types.ndarray(), n: ti.i32,
             start: ti.types.ndarray(), coarse: ti.types.ndarray(), res: ivec3, dx: ti.f32, h: ti.f32,
             inv_full: ti.f32, alpha_s: ti.f32, beta_thin: ti.f32, rho: ti.types.ndarray(),
             nrm: ti.types.ndarray(), near: ti.types.ndarray(),
             near_d2: ti.types.ndarray(), stats: ti.types.ndarray(), band: ti.types.ndarray(), skip: ti.f32):
    """Eq. 12 for every particle the coarse density cannot clear (≥ SKIP_COARSE: interior, it
    keeps the coarse value and identity anisotropy) and every inserted particle (its removal test
    needs the nearest neighbour). Where the coarse density is below LIKELY_SURFACE the particle is
    almost surely surface (93 % on a crown frame), and so is an inserted one (all of them there),
    so the same pass takes the Eq. 17–18 sums and finishes its anisotropy. The rest of the band
    (mostly interior: 5 % turn out surface) is marked in `band` for `_band_density`."""
    stats[0] = 0
    L = ti.Vector([res[a] * dx for a in ti.static(range(dim))])
    for i in range(n):
        xi = x[i]
        f = fl[i] & ~TRANSIENT
        if f != fl[i]:  # it was surface: back to identity (the sort carries stretch and axes)
            fl[i] = f
            stretch[i] = ti.Vector([1.0] * dim)
            axes[i] = ti.Matrix.identity(ti.f32, dim)
        r_i = _coarse_at(dim, coarse, xi, dx, res)
        best, best_d2 = -1, 1e30
        b = 0
        if (f & INSERTED) != 0:  # inserted where a sheet was thin: nearly always surface
            srho, sw, swd, swdd, best, best_d2 = _gather_walls(dim, True, True, x, m, i, xi, h, L, dx, res, start)
            near[i] = best          # for the removal test (Eq. 24), which reads it for inserted ones only
            near_d2[i] = best_d2
            r_i = srho * inv_full
            if r_i <= alpha_s and sw > 0.0:
                _shape(dim, i, sw, swd, swdd, beta_thin, fl, stretch, axes, nrm, stats)
        elif r_i < LIKELY_SURFACE and lvl[i] == 1:
            srho, sw, swd, swdd, best, best_d2 = _gather_walls(dim, False, True, x, m, i, xi, h, L, dx, res, start)
            r_i = srho * inv_full
            if r_i <= alpha_s and sw > 0.0:
                _shape(dim, i, sw, swd, swdd, beta_thin, fl, stretch, axes, nrm, stats)
        elif r_i < skip:
            b = 1  # Eq. 12 in `_band_density`
        band[i] = b
        rho[i] = r_i


@ti.kernel
def _band_list(band: ti.types.ndarray(), n: ti.i32, lst: ti.types.ndarray()) -> ti.i32:
    """The marked particles' indices in index order (so in cell order): one serial pass, cheaper
    than a parallel scan's three launches, and the grouping below is the same every run."""
    k = 0
    ti.loop_config(serialize=True)
    for i in range(n):
        if band[i] != 0:
            lst[k] = i
            k += 1
    return k


@ti.func
def _group_density(dim: ti.template(), G: ti.template(), mirror: ti.template(), x: ti.template(),
                   m: ti.template(), Y, U, Wl, h, dx, res, start: ti.template()):
    """Eq. 12 for G centres in one pass over the union of their neighbourhoods (`row_span_union`;
    G = 4 is 2.2× faster per centre than one gather each, measured on a crown frame).
    With `mirror` each centre adds the images across its one nearby wall (U[q]: that axis, 0
    without a wall; Wl[q]: the plane)."""
    inv_h2 = 1.0 / (h * h)
    S = ti.Vector([0.0] * G)
    lo, hi = rows_begin_union(dim, G, Y, h, dx, res)
    for ra in range(lo[0], hi[0] + 1):
        for rb in range(lo[1], hi[1] + 1):
            p0, p1 = row_span_union(dim, G, ra, rb, Y, h, dx, res, start)
            img = False
            if ti.static(mirror):
                for q in ti.static(range(G)):
                    uq = ti.Vector([U[q, a] for a in ti.static(range(dim))])
                    wq = ti.Vector([Wl[q, a] for a in ti.static(range(dim))])
                    yq = ti.Vector([Y[q, a] for a in ti.static(range(dim))])
                    img = img or _row_reaches_wall(dim, ra, rb, uq, wq, h - (uq * ti.abs(yq - wq)).sum(), dx)
            for j in range(p0, p1):
                xj = x[j]
                mj = m[j]
                for q in ti.static(range(G)):
                    yq = ti.Vector([Y[q, a] for a in ti.static(range(dim))])
                    d = xj - yq
                    S[q] += mj * ti.max(1.0 - d.norm_sqr() * inv_h2, 0.0)
                    if ti.static(mirror):
                        if img:
                            uq = ti.Vector([U[q, a] for a in ti.static(range(dim))])
                            wq = ti.Vector([Wl[q, a] for a in ti.static(range(dim))])
                            e = d + uq * (2.0 * wq - xj - yq - d)
                            S[q] += mj * ti.max(1.0 - e.norm_sqr() * inv_h2, 0.0) * uq.sum()
    return S


BAND_GROUP = 4  # band particles per shared gather (see _group_density)


@ti.kernel
def _band_density(dim: ti.template(), x: ti.types.ndarray(), m: ti.types.ndarray(), lst: ti.types.ndarray(),
                  nb: ti.i32, start: ti.types.ndarray(), res: ivec3, dx: ti.f32, h: ti.f32, inv_full: ti.f32,
                  rho: ti.types.ndarray()):
    """Eq. 12 for the band `_density` marked (coarse density in [LIKELY_SURFACE, SKIP_COARSE)),
    BAND_GROUP consecutive ones (neighbours in the sort) per shared gather (`_band_shape` then
    gives the few that turn out surface their Eq. 17–18 sums). A group with a particle near an
    edge or a corner of the domain (several walls), or spread over more than two cells, gathers
    one by one."""
    G = ti.static(BAND_GROUP)
    L = ti.Vector([res[a] * dx for a in ti.static(range(dim))])
    for k in range((nb + G - 1) // G):
        idx = ti.Vector([0] * G)
        Y = ti.Matrix.zero(ti.f32, G, dim)
        U = ti.Matrix.zero(ti.f32, G, dim)
        Wl = ti.Matrix.zero(ti.f32, G, dim)
        walls, several = 0, False
        for q in ti.static(range(G)):
            i = lst[ti.min(k * G + q, nb - 1)]  # a short last group repeats its last particle
            idx[q] = i
            xi = x[i]
            near_walls, wall = _near_walls(dim, xi, h, L)
            walls |= near_walls
            several = several or (near_walls & (near_walls - 1)) != 0
            for a in ti.static(range(dim)):
                Y[q, a] = xi[a]
                U[q, a] = ti.cast((near_walls >> a) & 1, ti.f32)
                Wl[q, a] = wall[a]
        for q in ti.static(range(1, G)):  # far apart (a jump in the sort): their union would be wasteful
            for a in ti.static(range(dim)):
                several = several or ti.abs(Y[q, a] - Y[0, a]) > 2.0 * dx
        if several:
            for q in range(G):  # a loop, not unrolled: one compiled gather, not G
                if k * G + q < nb:
                    i = lst[k * G + q]
                    srho, sw, swd, swdd, best, best_d2 = _gather_walls(dim, False, False, x, m, i, x[i], h, L, dx,
                                                                       res, start)
                    rho[i] = srho * inv_full
        else:
            S = ti.Vector([0.0] * G)
            if walls != 0:
                S = _group_density(dim, G, True, x, m, Y, U, Wl, h, dx, res, start)
            else:
                S = _group_density(dim, G, False, x, m, Y, U, Wl, h, dx, res, start)
            for q in ti.static(range(G)):
                if k * G + q < nb:
                    rho[idx[q]] = S[q] * inv_full


@ti.kernel
def _band_shape(dim: ti.template(), x: ti.types.ndarray(), m: ti.types.ndarray(), lvl: ti.types.ndarray(),
                fl: ti.types.ndarray(), stretch: ti.types.ndarray(), axes: ti.types.ndarray(),
                lst: ti.types.ndarray(), nb: ti.i32, start: ti.types.ndarray(), res: ivec3, dx: ti.f32, h: ti.f32,
                alpha_s: ti.f32, beta_thin: ti.f32, rho: ti.types.ndarray(), nrm: ti.types.ndarray(),
                stats: ti.types.ndarray()):
    """The band particles `_band_density` found to be surface after all (ρ ≤ α_∂Ω): the Eq. 17–18
    sums in a gather of their own. Its own kernel: inside `_band_density`'s unrolled group it was
    compiled BAND_GROUP times over, and that kernel took 85 s to compile on a fresh cache."""
    L = ti.Vector([res[a] * dx for a in ti.static(range(dim))])
    for j in range(nb):
        i = lst[j]
        if rho[i] <= alpha_s and lvl[i] == 1:
            srho, sw, swd, swdd, best, best_d2 = _gather_walls(dim, False, True, x, m, i, x[i], h, L, dx, res, start)
            if sw > 0.0:
                _shape(dim, i, sw, swd, swdd, beta_thin, fl, stretch, axes, nrm, stats)


@ti.kernel
def _reference(dim: ti.template(), x: ti.types.ndarray(), m: ti.types.ndarray(), lvl: ti.types.ndarray(),
               fl: ti.types.ndarray(), stretch: ti.types.ndarray(), axes: ti.types.ndarray(), n: ti.i32,
               res: ivec3, dx: ti.f32, h: ti.f32, inv_full: ti.f32, alpha_s: ti.f32, beta_thin: ti.f32,
               rho: ti.types.ndarray(), nrm: ti.types.ndarray(), near: ti.types.ndarray(),
               near_d2: ti.types.ndarray(), stats: ti.types.ndarray()):
    """Eq. 12 and 17–20 as written, for every particle from all n (the oracle of `_density`,
    `_band_density` and `_band_shape`): ρ_i = Σ_j m_j W_smooth(|x_j − x_i|, h) / ρ_full over the
    particles and, for each set of domain walls within h of x_i, their images across that set;
    the moments over the neighbours with mass; the anisotropy where ρ_i ≤ α_∂Ω and ℓ_i = 1; the
    nearest j ≠ i with mass within h (−1: none)."""
    stats[0] = 0
    L = ti.Vector([res[a] * dx for a in ti.static(range(dim))])
    for i in range(n):
        xi = x[i]
        near_walls, wall = _near_walls(dim, xi, h, L)
        srho, sw = 0.0, 0.0
        swd = ti.Vector([0.0] * dim)
        swdd = ti.Matrix.zero(ti.f32, dim, dim)
        best, best_d2 = -1, h * h
        for j in range(n):
            xj, mj = x[j], m[j]
            d = xj - xi
            for mask in ti.static(range(2 ** dim)):  # mask 0: the particle itself, then its images
                if (near_walls & mask) == mask:
                    e = _mirrored(dim, mask, d, xj, xi, wall)
                    r2 = e.norm_sqr()
                    if r2 < h * h:
                        w = 1.0 - r2 / (h * h)
                        srho += mj * w
                        if mj > 0.0:
                            sw += w
                            swd += w * e
                            swdd += w * e.outer_product(e)
                    if ti.static(mask == 0):
                        if j != i and mj > 0.0 and r2 < best_d2:
                            best, best_d2 = j, r2
        fl[i] = fl[i] & ~TRANSIENT
        stretch[i] = ti.Vector([1.0] * dim)
        axes[i] = ti.Matrix.identity(ti.f32, dim)
        rho[i] = srho * inv_full
        near[i] = best
        near_d2[i] = ti.select(best >= 0, best_d2, 1e30)
        if rho[i] <= alpha_s and sw > 0.0 and lvl[i] == 1:
            _shape(dim, i, sw, swd, swdd, beta_thin, fl, stretch, axes, nrm, stats)


class Anisotropy:
    """Per-particle density ρ (Eq. 12, 1 = a full lattice), the outward normal and the SURFACE and
    THIN flags (Eq. 17–20; stretch and axes go to the particles themselves, which the sort carries).
    Work arrays are sized to the particle capacity once and grown rarely."""

    def __init__(self, dim: int, grid, params):
        self.dim, self.grid, self.prm = dim, grid, params
        self.dx = grid.dx
        self.h = params.radius * grid.dx
        self.full = full_lattice_density(dim, grid.dx, np.full(dim, 0.25 * grid.dx), self.h)
        self.beta_thin = params.beta_thin if dim == 3 else params.beta_thin_2d
        k1 = 1.0 - np.array([-2, -1, 0, 1, 2]) ** 2 / 6.25
        self.coarse_full = float(2 ** dim * k1.sum() ** dim)     # a full lattice's coarse sum
        self.coarse = ti.ndarray(ti.f32, grid.nc)   # coarse cell density (1 = full), see _coarse_density
        self.tmp = ti.ndarray(ti.f32, grid.nc)
        self.cmass = ti.ndarray(ti.f32, grid.nc)    # particle mass per cell, for the coarse density of merged ones
        self.stats = ti.ndarray(ti.i32, 1)          # [0]: thin particles of the last analysis
        self.cap = 0

    def _ensure(self, cap):
        if cap > self.cap:
            self.cap = cap
            d = self.dim
            self.rho = ti.ndarray(ti.f32, cap)             # Eq. 12 density (1 = full lattice)
            self.nrm = ti.Vector.ndarray(d, ti.f32, cap)   # outward unit normal; valid where SURFACE is set
            self.near = ti.ndarray(ti.i32, cap)            # nearest real neighbour (−1: none gathered)
            self.near_d2 = ti.ndarray(ti.f32, cap)         # its squared distance (m²)
            self.mark = ti.ndarray(ti.i32, cap)            # the band's marks (see _density)
            self.band = ti.ndarray(ti.i32, cap)            # the band's particle indices

    def analyse(self, p, cells, exact: bool = False) -> None:
        """Eq. 12 density and Eq. 17–20 anisotropy and thin flags for every particle. `exact`: no
        particle keeps the coarse density (every one is gathered; for tests and references)."""
        cells.require_fresh(p, "the anisotropy (Eq. 12, 17–20)")
        self._ensure(p.capacity)
        g = self.grid
        a, b = (self.coarse, self.tmp) if self.dim == 3 else (self.tmp, self.coarse)  # the result in coarse
        src = cells.count
        if p.level_max > 1:  # merged particles (SPEC §3): mass, not count, or the deep zone reads thin
            cells.cell_mass(p, self.cmass)
            src = self.cmass
        _coarse_density(self.dim, src, g.res3, g.nc, 1.0 / self.coarse_full, a, b)
        args = (self.dim, p.x, p.m, p.level, p.flags, p.stretch, p.axes, p.n, cells.start)
        _density(*args, self.coarse, g.res3, self.dx, self.h, 1.0 / self.full, self.prm.alpha_surface,
                 self.beta_thin, self.rho, self.nrm, self.near, self.near_d2, self.stats, self.mark,
                 1e30 if exact else SKIP_COARSE)
        nb = _band_list(self.mark, p.n, self.band)
        if nb:
            _band_density(self.dim, p.x, p.m, self.band, nb, cells.start, g.res3, self.dx, self.h, 1.0 / self.full,
                          self.rho)
            _band_shape(*args[:7], self.band, nb, cells.start, g.res3, self.dx, self.h, self.prm.alpha_surface,
                        self.beta_thin, self.rho, self.nrm, self.stats)

    def reference(self, p) -> None:
        """The same quantities from `_reference` (O(n²): for tests, a few thousand particles)."""
        self._ensure(p.capacity)
        g = self.grid
        _reference(self.dim, p.x, p.m, p.level, p.flags, p.stretch, p.axes, p.n, g.res3, self.dx, self.h,
                   1.0 / self.full, self.prm.alpha_surface, self.beta_thin, self.rho, self.nrm, self.near,
                   self.near_d2, self.stats)

    def n_thin(self) -> int:
        return int(self.stats.to_numpy()[0])
