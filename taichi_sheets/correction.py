"""Anisotropic position correction (SPEC §4, Ando §5.2 Eq. 18): weak springs between particles
closer than their mean radius keep the spacing even, then each moved particle re-samples its
velocity from its neighbours with the sharp kernel.

In the anisotropic version the separation is measured in i's stretched frame,
s = ½(I + G_i)(x_i − x_j), G_i = R diag(σ1/σk)^½ Rᵀ clamped at `max_stretch`, so neighbours across a
flat distribution look farther away and the springs mostly act along the sheet. At the surface the
outward component is removed (the correction adds no volume); in a thin sheet the whole normal
component is, so the sheet is not pushed apart into two layers.
"""
import taichi as ti

from .funcs import ivec3, row_span, row_span_union, rows_begin, rows_begin_union, sample_nodes, w_sharp, w_smooth
from .particles import SURFACE, THIN

MAX_STEP = 0.1  # largest relaxation per substep, dt·k: a spring stiffer than 1/dt would overshoot


@ti.func
def _radius(dim: ti.template(), level, d0):
    """Particle radius d0·ℓ^(1/d) (SPEC §1); unit particles skip the pow, which is costly per pair."""
    r = d0
    if level != 1:
        r = d0 * ti.pow(ti.cast(level, ti.f32), 1.0 / dim)
    return r


@ti.func
def _spring(dim: ti.template(), aniso: ti.template(), x: ti.template(), m: ti.template(), lvl: ti.template(), i, j,
            xi, r_i, M, d0):
    """One term of Eq. 18: W_smooth(|s|, r̄)·r̄·s/|s|, s = M(x_i − x_j) (without `aniso`, static,
    M = I). M's eigenvalues are ½(1 + g_a) ≥ 1, so |s| ≥ |x_i − x_j|: a pair farther than r_i is
    out of reach before the product (r̄ = r_i for unit particles; a merged neighbour is found
    within r_i only, like the gather radius)."""
    f = ti.Vector([0.0] * dim)
    d = xi - x[j]
    d2 = d.norm_sqr()
    if d2 < r_i * r_i and j != i and m[j] > 0.0:
        rbar = 0.5 * (r_i + _radius(dim, lvl[j], d0))
        s = d
        if ti.static(aniso):
            s = M @ d
        ds2 = s.norm_sqr()
        if ds2 < rbar * rbar and ds2 > 1e-8 * rbar * rbar:
            f = w_smooth(ds2, rbar) * rbar * s / ti.sqrt(ds2)
    return f


@ti.func
def _springs(dim: ti.template(), unit: ti.template(), aniso: ti.template(), x: ti.template(), m: ti.template(),
             lvl: ti.template(), i, xi, r_i, M, d0, dx, res, start: ti.template()):
    """Σ of Eq. 18 over i's neighbours within r_i. With `unit` (static: every particle has level 1,
    so r̄ = r_i = d0) the loop is branch-free: 13 % faster than testing each pair, since a
    handful of the ~55 particles a d0 gather visits are in reach, in no predictable order."""
    disp = ti.Vector([0.0] * dim)
    inv_r2 = 1.0 / (r_i * r_i)
    eps = 1e-8 * r_i * r_i
    lo, hi = rows_begin(dim, xi, r_i, dx, res)
    for ra in range(lo[0], hi[0] + 1):
        for rb in range(lo[1], hi[1] + 1):
            p0, p1 = row_span(dim, ra, rb, xi, r_i, dx, res, start)
            for j in range(p0, p1):
                if ti.static(unit):
                    s = xi - x[j]
                    if ti.static(aniso):
                        s = M @ s
                    ds2 = s.norm_sqr()  # j = i: s = 0, no term
                    w = ti.max(1.0 - ds2 * inv_r2, 0.0) * ti.select(ds2 > eps and m[j] > 0.0, 1.0, 0.0)
                    disp += (w * r_i / ti.sqrt(ti.max(ds2, eps))) * s
                else:
                    disp += _spring(dim, aniso, x, m, lvl, i, j, xi, r_i, M, d0)
    return disp


@ti.func
def _sharp_velocity(dim: ti.template(), x: ti.template(), v: ti.template(), m: ti.template(), y, h, dx, res,
                    start: ti.template(), vi):
    """Sharp-kernel velocity at y from the snapshot's particles (u(x_i) ≈ u_i near a particle);
    vi where no particle has weight."""
    sw = 0.0
    su = ti.Vector([0.0] * dim)
    lo, hi = rows_begin(dim, y, h, dx, res)
    for ra in range(lo[0], hi[0] + 1):
        for rb in range(lo[1], hi[1] + 1):
            p0, p1 = row_span(dim, ra, rb, y, h, dx, res, start)
            for j in range(p0, p1):
                w = m[j] * w_sharp((x[j] - y).norm_sqr(), h)
                sw += w
                su += w * v[j]
    out = vi
    if sw > 0.0:
        out = su / sw
    return out


@ti.func
def _frame(dim: ti.template(), i, stretch: ti.template(), axes: ti.template(), max_stretch):
    """½(I + G_i), G_i = Σ g_a r_a r_aᵀ with g_a = (σ1/σa)^½ clamped (SPEC §4)."""
    R = axes[i]
    M = 0.5 * ti.Matrix.identity(ti.f32, dim)
    for a in ti.static(range(dim)):
        g = ti.min(ti.sqrt(1.0 / ti.max(stretch[i][a], 1e-12)), max_stretch)
        col = ti.Vector([R[b, a] for b in ti.static(range(dim))])
        M += 0.5 * g * col.outer_product(col)
    return M


@ti.func
def _limit(dim: ti.template(), colliders: ti.template(), f, disp, i, axes: ti.template(), nrm: ti.template(), r_i,
           xi, dx, res, solid_phi: ti.template()):
    """No volume from the correction: in a thin sheet the normal component goes, at the surface
    the outward one; before those, within r_i of a domain wall, the component towards it (the wall is a
    mirror plane: the particles' images beyond it would cancel the push that their absence leaves;
    without this, a capillary wave's surface particles were pushed into the walls and a bump grew two
    cells from each, RMS/a0 0.123 instead of 0.011 at 24 cells per wavelength); within r_i of a static
    collider (`colliders`), the component into it, for the same reason (its springs have no neighbours
    inside the solid; advection's push-out would move the particle back, along the collider: a crowded
    row at every contact); then |Δx| ≤ r_i."""
    for a in ti.static(range(dim)):
        if xi[a] < r_i and disp[a] < 0.0:
            disp[a] = 0.0
        if xi[a] > res[a] * dx - r_i and disp[a] > 0.0:
            disp[a] = 0.0
    nv = ti.Vector([0.0] * dim)  # the normal whose component goes (0: none)
    if (f & THIN) != 0:
        R = axes[i]
        nv = ti.Vector([R[b, dim - 1] for b in ti.static(range(dim))])  # sheet normal
        disp -= disp.dot(nv) * nv
    elif (f & SURFACE) != 0:
        out = disp.dot(nrm[i])
        if out > 0.0:
            nv = nrm[i]
            disp -= out * nv
    for a in ti.static(range(dim)):  # that removal turned Δx into a wall: take out e_a's part ⊥ n as well
        if (xi[a] < r_i and disp[a] < 0.0) or (xi[a] > res[a] * dx - r_i and disp[a] > 0.0):
            u = -nv[a] * nv
            u[a] += 1.0
            uu = u.norm_sqr()
            if uu > 1e-12:
                disp -= disp.dot(u) / uu * u
    if ti.static(colliders):  # its part ⊥ n, as at a wall: the surface and sheet rules keep holding
        phi, grad = sample_nodes(dim, solid_phi, xi, dx, res)
        if phi < r_i:
            ns = grad.normalized(1e-12)  # out of the solid
            if disp.dot(ns) < 0.0:
                u = ns - ns.dot(nv) * nv
                uu = u.norm_sqr()
                if uu > 1e-12:
                    disp -= disp.dot(u) / uu * u
    L = disp.norm()
    if L > r_i:
        disp *= r_i / L
    return disp


@ti.func
def _springs_pair(dim: ti.template(), aniso: ti.template(), x: ti.template(), m: ti.template(), Y, Ma, Mb, r,
                  dx, res, start: ti.template()):
    """The unit-level Eq. 18 sums of two particles (rows of Y) in one pass over the union of
    their neighbourhoods (`row_span_union`): 1.3× faster than two gathers. Each sum sees the
    same terms as its own gather (the others weigh 0)."""
    inv_r2 = 1.0 / (r * r)
    eps = 1e-8 * r * r
    ya = ti.Vector([Y[0, a] for a in ti.static(range(dim))])
    yb = ti.Vector([Y[1, a] for a in ti.static(range(dim))])
    da = ti.Vector([0.0] * dim)
    db = ti.Vector([0.0] * dim)
    lo, hi = rows_begin_union(dim, 2, Y, r, dx, res)
    for ra in range(lo[0], hi[0] + 1):
        for rb in range(lo[1], hi[1] + 1):
            p0, p1 = row_span_union(dim, 2, ra, rb, Y, r, dx, res, start)
            for j in range(p0, p1):
                xj = x[j]
                has = m[j] > 0.0
                s = ya - xj
                t = yb - xj
                if ti.static(aniso):
                    s = Ma @ s
                    t = Mb @ t
                ds2 = s.norm_sqr()
                dt2 = t.norm_sqr()
                w = ti.max(1.0 - ds2 * inv_r2, 0.0) * ti.select(ds2 > eps and has, 1.0, 0.0)
                w2 = ti.max(1.0 - dt2 * inv_r2, 0.0) * ti.select(dt2 > eps and has, 1.0, 0.0)
                da += (w * r / ti.sqrt(ti.max(ds2, eps))) * s
                db += (w2 * r / ti.sqrt(ti.max(dt2, eps))) * t
    return da, db


@ti.func
def _sharp_pair(dim: ti.template(), x: ti.template(), v: ti.template(), m: ti.template(), Y, h, dx, res,
                start: ti.template(), va, vb):
    """`_sharp_velocity` at two points in one pass over the union of their neighbourhoods."""
    ya = ti.Vector([Y[0, a] for a in ti.static(range(dim))])
    yb = ti.Vector([Y[1, a] for a in ti.static(range(dim))])
    swa, swb = 0.0, 0.0
    sua = ti.Vector([0.0] * dim)
    sub = ti.Vector([0.0] * dim)
    lo, hi = rows_begin_union(dim, 2, Y, h, dx, res)
    for ra in range(lo[0], hi[0] + 1):
        for rb in range(lo[1], hi[1] + 1):
            p0, p1 = row_span_union(dim, 2, ra, rb, Y, h, dx, res, start)
            for j in range(p0, p1):
                xj, vj, mj = x[j], v[j], m[j]
                wa = mj * w_sharp((xj - ya).norm_sqr(), h)
                wb = mj * w_sharp((xj - yb).norm_sqr(), h)
                swa += wa
                sua += wa * vj
                swb += wb
                sub += wb * vj
    oa, ob = va, vb
    if swa > 0.0:
        oa = sua / swa
    if swb > 0.0:
        ob = sub / swb
    return oa, ob


@ti.kernel
def _offsets_pairs(dim: ti.template(), colliders: ti.template(), x: ti.types.ndarray(), v: ti.types.ndarray(),
                   m: ti.types.ndarray(),
                   lvl: ti.types.ndarray(), fl: ti.types.ndarray(), stretch: ti.types.ndarray(), axes: ti.types.ndarray(),
                   nrm: ti.types.ndarray(), n: ti.i32, start: ti.types.ndarray(), res: ivec3, dx: ti.f32,
                   d0: ti.f32, dt: ti.f32, k: ti.f32, max_stretch: ti.f32, factor: ti.f32,
                   solid_phi: ti.types.ndarray(), dxc: ti.types.ndarray(), vnew: ti.types.ndarray()) -> ti.i32:
    """`_offsets` for unit-level particles, two neighbours in the sort (i, i + 1) at a time:
    their spring sums and their velocity re-sampling each in one shared pass (a particle far from
    its partner, at a jump in the sort, goes alone)."""
    moved = 0
    for c in range((n + 1) // 2):
        ia = 2 * c
        ib = ti.min(ia + 1, n - 1)   # an odd count: the last one pairs with itself, written once
        Y = ti.Matrix.zero(ti.f32, 2, dim)
        for a in ti.static(range(dim)):
            Y[0, a] = x[ia][a]
            Y[1, a] = x[ib][a]
        fa, fb = fl[ia], fl[ib]
        Ma = ti.Matrix.identity(ti.f32, dim)
        Mb = ti.Matrix.identity(ti.f32, dim)
        surf = (fa & SURFACE) != 0 or (fb & SURFACE) != 0
        if (fa & SURFACE) != 0:
            Ma = _frame(dim, ia, stretch, axes, max_stretch)
        if (fb & SURFACE) != 0:
            Mb = _frame(dim, ib, stretch, axes, max_stretch)
        far = (x[ia] - x[ib]).norm_sqr() > dx * dx
        da = ti.Vector([0.0] * dim)
        db = ti.Vector([0.0] * dim)
        if far:
            da = _springs(dim, True, True, x, m, lvl, ia, x[ia], d0, Ma, d0, dx, res, start)
            db = _springs(dim, True, True, x, m, lvl, ib, x[ib], d0, Mb, d0, dx, res, start)
        elif surf:
            da, db = _springs_pair(dim, True, x, m, Y, Ma, Mb, d0, dx, res, start)
        else:
            da, db = _springs_pair(dim, False, x, m, Y, Ma, Mb, d0, dx, res, start)
        step = ti.min(dt * k, MAX_STEP)
        da = _limit(dim, colliders, fa, ti.select(m[ia] > 0.0, step, 0.0) * da, ia, axes, nrm, d0, x[ia], dx, res,
                    solid_phi)
        db = _limit(dim, colliders, fb, ti.select(m[ib] > 0.0, step, 0.0) * db, ib, axes, nrm, d0, x[ib], dx, res,
                    solid_phi)
        dxc[ia] = da
        dxc[ib] = db
        h = factor * d0
        ma = da.norm_sqr() > 1e-6 * h * h   # see `_offsets`
        mb = db.norm_sqr() > 1e-6 * h * h
        va, vb = v[ia], v[ib]
        if ma and mb and not far:
            for a in ti.static(range(dim)):
                Y[0, a] += da[a]
                Y[1, a] += db[a]
            va, vb = _sharp_pair(dim, x, v, m, Y, h, dx, res, start, va, vb)
        else:
            if ma:
                va = _sharp_velocity(dim, x, v, m, x[ia] + da, h, dx, res, start, va)
            if mb:
                vb = _sharp_velocity(dim, x, v, m, x[ib] + db, h, dx, res, start, vb)
        vnew[ia] = va
        vnew[ib] = vb
        moved += ti.select(ma, 1, 0) + ti.select(mb and ib != ia, 1, 0)
    return moved


@ti.kernel
def _offsets(dim: ti.template(), colliders: ti.template(), x: ti.types.ndarray(), v: ti.types.ndarray(),
             m: ti.types.ndarray(),
             lvl: ti.types.ndarray(), fl: ti.types.ndarray(), stretch: ti.types.ndarray(),
             axes: ti.types.ndarray(), nrm: ti.types.ndarray(), n: ti.i32, start: ti.types.ndarray(), res: ivec3,
             dx: ti.f32, d0: ti.f32, dt: ti.f32, k: ti.f32, max_stretch: ti.f32, factor: ti.f32,
             solid_phi: ti.types.ndarray(), dxc: ti.types.ndarray(), vnew: ti.types.ndarray()) -> ti.i32:
    """Each particle's Eq. 18 displacement and its velocity re-sampled at the moved position, both
    from the unmoved snapshot (nothing moves before `_apply`), so one pass does both. For any
    levels (merged particles); all-unit runs take `_offsets_pairs`."""
    moved = 0
    for i in range(n):
        xi = x[i]
        r_i = _radius(dim, lvl[i], d0)
        f = fl[i]
        disp = ti.Vector([0.0] * dim)
        if m[i] > 0.0:
            if (f & SURFACE) != 0:  # only surface particles have a stretched frame (else G = I)
                disp = _springs(dim, False, True, x, m, lvl, i, xi, r_i, _frame(dim, i, stretch, axes, max_stretch), d0,
                                dx, res, start)
            else:
                disp = _springs(dim, False, False, x, m, lvl, i, xi, r_i, ti.Matrix.identity(ti.f32, dim), d0, dx, res,
                                start)
        disp = _limit(dim, colliders, f, disp * ti.min(dt * k, MAX_STEP), i, axes, nrm, r_i, xi, dx, res, solid_phi)
        dxc[i] = disp
        vi = v[i]
        h = factor * r_i
        # below 1e-3·h the particle's own sharp weight (≥ 1e5) outweighs its neighbours' by 1e3:
        # the re-sampled velocity would be its own to 1e-3, so the gather is skipped
        if disp.norm_sqr() > 1e-6 * h * h:
            moved += 1
            vi = _sharp_velocity(dim, x, v, m, xi + disp, h, dx, res, start, vi)
        vnew[i] = vi
    return moved


@ti.kernel
def _apply(dim: ti.template(), x: ti.types.ndarray(), v: ti.types.ndarray(), n: ti.i32, dxc: ti.types.ndarray(),
           vnew: ti.types.ndarray(), res: ivec3, dx: ti.f32, margin: ti.f32):
    for i in range(n):
        xn = x[i] + dxc[i]
        for a in ti.static(range(dim)):
            xn[a] = ti.min(ti.max(xn[a], margin), res[a] * dx - margin)
        x[i] = xn
        v[i] = vnew[i]


class Correction:
    def __init__(self, dim: int, grid, params, density: float = 1000.0, viscosity: float = 0.0):
        """`viscosity`: the least viscous liquid's μ (Pa·s) where the viscous solve runs, else 0."""
        self.dim, self.grid, self.prm = dim, grid, params
        self.density, self.viscosity = float(density), float(viscosity)
        self.cap = 0
        self.moved = 0

    def _ensure(self, cap):
        if cap > self.cap:
            self.cap = cap
            self.dxc = ti.Vector.ndarray(self.dim, ti.f32, cap)   # correction displacement (m)
            self.vnew = ti.Vector.ndarray(self.dim, ti.f32, cap)  # re-sampled velocity (m/s)

    def stiffness(self, speed: float) -> float:
        """The springs' k (1/s): the configured one, times min(1, Re_Δ) where `reynolds_limited` and
        the viscous solve runs (Re_Δ = ρ·max|u|·Δx/μ, μ the least viscous liquid's). The springs even
        out the spacing that FLIP's particle-scale velocity noise disorders; the viscous solve damps
        that noise at ν/Δx² against the flow's max|u|/Δx, so below Re_Δ = 1 little is left to even
        out, and what the springs then relax is the lattice strain of a smooth slow flow (a drop
        deformed by 10 % has its spacing 5 % short across and 10 % long along: the springs widen
        it), an elastic force the liquid does not have: an overdamped drop (Oh = 10, Re_Δ ~ 4e-4)
        relaxed 1.42× faster than Stokes flow with k = 50/s, 1.20× with 1.5/s, 1.00× with 1e-3/s."""
        k = self.prm.stiffness
        if self.prm.reynolds_limited and self.viscosity > 0.0:
            k *= min(1.0, self.density * speed * self.grid.dx / self.viscosity)
        return k

    def apply(self, p, cells, nrm, dt: float, speed: float = float("inf")) -> None:
        """Springs from the sorted positions, velocity re-sampling, then the move (all from one
        snapshot, so the result does not depend on the order of particles). `nrm`: the outward
        normals of this snapshot's surface particles (`Anisotropy.nrm`); `speed`: max|u| (m/s)."""
        cells.require_fresh(p, "the position correction")
        self._ensure(p.capacity)
        g, prm = self.grid, self.prm
        d0 = 0.5 * g.dx
        k = self.stiffness(speed)
        if p.level_max == 1:
            self.moved = _offsets_pairs(self.dim, g.has_solids, p.x, p.v, p.m, p.level, p.flags, p.stretch, p.axes,
                                        nrm, p.n, cells.start, g.res3, g.dx, d0, dt, k, prm.max_stretch,
                                        prm.resample_radius, g.solid_phi, self.dxc, self.vnew)
        else:
            self.moved = _offsets(self.dim, g.has_solids, p.x, p.v, p.m, p.level, p.flags, p.stretch, p.axes, nrm,
                                  p.n, cells.start, g.res3, g.dx, d0, dt, k, prm.max_stretch,
                                  prm.resample_radius, g.solid_phi, self.dxc, self.vnew)
        _apply(self.dim, p.x, p.v, p.n, self.dxc, self.vnew, g.res3, g.dx, 0.1 * g.dx)
        cells.moved_by(d0 * p.level_max ** (1.0 / self.dim), "the position correction")  # |Δx| ≤ r_i (_limit)
