"""Implicit variational viscosity (SPEC §11; Batty & Bridson 2008).

The viscous step minimises, over the face velocities u,
    ½ Σ_f ρ V_f (u_f − u*_f)² + dt Σ μ V |D(u)|²_F,   D = ½(∇u + ∇uᵀ),
with D's diagonal sampled at cell centres (weight V_c) and its off-diagonal at cell edges (3D; nodes
in 2D, weight V_e). Its optimality condition is ρV_f(u − u*)/dt = [∇·(2μV D)]_f, an SPD system; the
weights V are the liquid's volume fractions, so where the liquid ends the stress weights go to zero
and the free surface is traction-free with no special case. Solid walls enter as ghost velocities
(no-slip: the mirror −u, so the wall itself sits at rest between the two samples; free slip: +u).

Unknown: δ = u − u* on every open face that a liquid weight touches; (V_f + K)δ = −K u*, K = dt/(ρΔx²)·Lᵀ W L.
Solved by Jacobi-preconditioned CG (`linsolve.PCG`) on persistent arrays, from δ = 0, i.e. warm
started at u*. The scheme is unconditionally stable: there is no viscous time-step limit.

`method="laplacian"` replaces |D|² by the component-wise |∇u|²/2: the "plain Laplacian" that the
tests show is wrong at free surfaces (it damps rigid rotation).

V from the density level set: the quadratic B-spline density ρ (1 inside, ½ at the surface),
interpolated to the sample (cell centre, face, edge) and turned into the liquid fraction of a
cell-sized box there (`_fraction`). Cells inside colliders take their liquid neighbours' ρ.
"""
import math

import numpy as np
import taichi as ti

from .funcs import block_total, cell_of, depth, inside, ivec3, lin, ncells, unit, unlin
from .particles import LIQUID_MASK, LIQUID_SHIFT
from .linsolve import PCG, jacobi
from .linsolve.cg import BLOCK
from .linsolve.multigrid import ActiveRows, hierarchy, vcycle

MIN_DIAG = 1e-12  # faces whose row is this close to zero touch no liquid: not unknowns
MG_PARALLEL_CELLS = 60_000  # a V-cycle level's loops run in parallel from this many cells (CPU; as pressure's)
# the velocity V-cycles (this solve's preconditioner and the coupled solve's velocity block): Gauss–Seidel
# sweeps before and after, ω (unused by Gauss–Seidel), Jacobi sweeps on the coarsest level
MG_SMOOTH, MG_OMEGA, MG_COARSE_SWEEPS = 2, 0.67, 30


@ti.func
def _fidx(dim: ti.template(), I, a: ti.template(), resf):
    return lin(dim, I, resf) * dim + a


@ti.func
def _open(dim: ti.template(), w: ti.template(), I, a: ti.template(), res):
    """Face (I, a) exists and is open (not a domain wall, not inside a collider)."""
    ok = True
    for b in ti.static(range(dim)):
        if I[b] < 0 or I[b] > res[b] - (0 if b == a else 1):
            ok = False
    out = False
    if ok:
        out = w[I][a] > 0.0
    return out


@ti.func
def _edge_ok(dim: ti.template(), I, a: ti.template(), b: ti.template(), res):
    """Edge (a, b) at I exists: I_a ∈ [0, n_a], I_b ∈ [0, n_b], the other axis a cell index."""
    ok = True
    for c in ti.static(range(dim)):
        if ti.static(c != a and c != b):
            if I[c] >= res[c]:
                ok = False
    return ok


@ti.func
def _cell(dim: ti.template(), I, res):
    """Cell index with the index clamped into the domain (samples outside read the wall's cell)."""
    J = I
    for a in ti.static(range(dim)):
        J[a] = ti.min(ti.max(J[a], 0), res[a] - 1)
    return lin(dim, J, res)


@ti.func
def _fraction(rho):
    """Liquid fraction of a cell-sized box centred where the B-spline density reads ρ: for a flat
    surface the box holds depth(ρ) + ½ (funcs.depth inverts the density's profile). So the
    fractions end where the particles end, as Batty & Bridson's level-set fractions do; the smeared
    density itself would give the air beyond the particles mass and pull momentum out of the liquid."""
    return ti.min(ti.max(depth(rho) + 0.5, 0.0), 1.0)


FILM_MIN = 0.2  # thinnest film (cells) the wall-drag correction reads: its weight is at most 1.5/FILM_MIN² = 37.5×


@ti.func
def _blocked(dim: ti.template(), solid: ti.types.ndarray(), J, res):
    """Cell J lies outside the domain or inside a collider."""
    out = True
    if inside(dim, J, res):
        out = solid[lin(dim, J, res)] != 0
    return out


@ti.func
def _film_drag(dim: ti.template(), vol: ti.types.ndarray(), rho: ti.types.ndarray(), solid: ti.types.ndarray(), I,
               a: ti.template(), b: ti.template(), res):
    """Factor on the no-slip shear weight of edge (a, b) at I on a wall (the domain's or a collider's:
    the two cells on one side of the edge along a or b blocked, the two on the other open) where the
    liquid along the wall is thinner than the grid resolves: 1.5·(Δx/h)², at least 1, h the liquid in
    the two open cell rows along the wall (their fractions, cells; a blocked second row holds none). A
    film of thickness h on a no-slip wall is sheared across h (wall stress 3μū/h: drag 3ν/h² on its
    mean speed ū, flux g sinθ h³/(3ν) down a slope), but the grid shears the wall's cells over Δx/2
    whatever h is, so below a cell the drag per unit mass stopped growing as the film thinned: a film
    half a cell thick slid 3.96× too fast down a slope, and the blood drop's lamella (under half a
    cell) slid on to the walls. A face next to the wall carries the film's mean speed (its fraction ×
    Δx is h), so the factor makes its drag 3ν/h²: nusselt_film's flux 0.88 of exact at ½ cell and
    1.000 at 1 (1.5× with the plain weight, whose bottom face read the surface speed); the factor is 1
    from h = √1.5 cells on (flux +12 % at 2 cells, +3 % at 4: resolved). A collider's staircase has
    such straight stretches between its steps (its corners have 1 or 3 open cells: no film there); the
    density's B-spline is mirrored at the domain's walls but not at a collider's, so the mass it spread
    into the collider's cell (raw ρ) is added back to the first row, as the mirror would: a film ½ / 1 cell
    thick on a collider moves at 0.98 / 1.000 of the same film's speed on the domain's floor (0.34 / 0.57
    without it). Its flux read as Σ V_f·u stays 0.52 / 0.76 of exact there: the face fractions miss the
    same leaked mass (the collider's density is not mirrored: open)."""
    f = 1.0
    for n in ti.static((a, b)):
        t = a + b - n
        en = unit(dim, n)
        et = unit(dim, t)
        # the four cells around the edge: I − o_a·e_a − o_b·e_b; along n the side o_n = 1 is below the edge
        lo_blocked = _blocked(dim, solid, I - en, res) and _blocked(dim, solid, I - en - et, res)
        hi_blocked = _blocked(dim, solid, I, res) and _blocked(dim, solid, I - et, res)
        if lo_blocked != hi_blocked:
            h = 0.0
            for row in ti.static(range(2)):
                r = 0.0
                for o in ti.static(range(2)):
                    J = I - o * et + row * en
                    if hi_blocked:
                        J = I - o * et - (row + 1) * en
                    if not _blocked(dim, solid, J, res):
                        r += 0.5 * vol[lin(dim, J, res)]
                        if ti.static(row == 0):
                            K = J - en if lo_blocked else J + en
                            if inside(dim, K, res):
                                r += 0.5 * ti.min(ti.max(rho[lin(dim, K, res)], 0.0), 1.0)
                h += _fraction(r)
            f = ti.max(1.0, 1.5 / ti.max(h, FILM_MIN) ** 2)
    return f


@ti.kernel
def _fractions(dim: ti.template(), rho: ti.types.ndarray(), solid: ti.types.ndarray(), res: ivec3,
               vol: ti.types.ndarray()):
    """The density level set where it is sampled: ρ at cell centres, clamped to [0, 1]; cells inside
    colliders take their liquid neighbours' largest (the liquid continues to the wall)."""
    for c in range(ncells(dim, res)):
        vol[c] = ti.min(ti.max(rho[c], 0.0), 1.0)
    for c in range(ncells(dim, res)):
        if solid[c] != 0:
            I = unlin(dim, c, res)
            v = 0.0
            for a in ti.static(range(dim)):
                for s in ti.static((-1, 1)):
                    J = I + s * unit(dim, a)
                    if J[a] >= 0 and J[a] < res[a]:
                        j = lin(dim, J, res)
                        if solid[j] == 0:
                            v = ti.max(v, ti.min(ti.max(rho[j], 0.0), 1.0))
            vol[c] = v


@ti.kernel
def _weights(dim: ti.template(), laplacian: ti.template(), vol: ti.types.ndarray(), rho: ti.types.ndarray(),
             solid: ti.types.ndarray(),
             mu: ti.types.ndarray(),
             w: ti.types.ndarray(), res: ivec3, resf: ivec3, slip: ti.f32, film: ti.i32, coef: ti.f32,
             min_diag: ti.f32,
             vcm: ti.types.ndarray(), ve: ti.types.ndarray(), vf: ti.types.ndarray(), diag: ti.types.ndarray()):
    """Stress weights μV at cells (vcm) and edges (ve), face mass weights V_f and the diagonal of
    V_f + K (Jacobi). Every open face that any weight touches is an unknown (diag > 0), also an air
    face with no mass of its own (Batty & Bridson solve for every non-solid face): a face held at its
    extrapolated value inside a stress stencil would shear the surface layer of a rigid motion."""
    for c in range(ncells(dim, res)):
        vcm[c] = mu[c] * _fraction(vol[c]) if solid[c] == 0 else 0.0
    for f in range(ncells(dim, resf)):
        I = unlin(dim, f, resf)
        for a in ti.static(range(dim)):
            for b in ti.static(range(dim)):
                if ti.static(a < b):
                    s = 0.0
                    if _edge_ok(dim, I, a, b, res):
                        r = 0.0
                        m = 0.0
                        inv = 0.0
                        mlo = 1e30
                        mhi = 0.0
                        n_open = 0
                        for o in ti.static(ti.grouped(ti.ndrange(2, 2))):
                            J = I - o[0] * unit(dim, a) - o[1] * unit(dim, b)
                            k = _cell(dim, J, res)
                            r += vol[k]
                            m += mu[k]
                            mlo = ti.min(mlo, mu[k])
                            mhi = ti.max(mhi, mu[k])
                            if mu[k] > 0.0:
                                inv += 1.0 / mu[k]
                            if not _blocked(dim, solid, J, res):
                                n_open += 1
                        if mhi > mlo:
                            # two liquids meet at the edge: the shear stress across their interface is
                            # continuous, so its μ is the harmonic mean (a layered film's exact rate)
                            m = 0.0
                            if mlo > 0.0:
                                m = 16.0 / inv
                        # the quarter boxes inside a wall or collider hold no liquid: with the
                        # mirrored ghost the wall sits on the edge, and a full weight would count
                        # the wall's shear twice
                        s = 0.25 * m * _fraction(0.25 * r) * (0.25 * n_open)
                        if film != 0 and slip < 0.0 and n_open == 2:
                            s *= _film_drag(dim, vol, rho, solid, I, a, b, res)
                    ve[f][a + b - 1] = s
    for f in range(ncells(dim, resf)):
        I = unlin(dim, f, resf)
        for a in ti.static(range(dim)):
            fi = _fidx(dim, I, a, resf)
            m = 0.0
            d = 0.0
            if _open(dim, w, I, a, res):
                e = unit(dim, a)
                m = _fraction(0.5 * (vol[lin(dim, I, res)] + vol[lin(dim, I - e, res)])) * w[I][a]
                acc = 2.0 * (vcm[lin(dim, I, res)] + vcm[lin(dim, I - e, res)])
                for b in ti.static(range(dim)):
                    if ti.static(b != a):
                        eb = unit(dim, b)
                        k = a + b - 1
                        flo = 1.0 if _open(dim, w, I - eb, a, res) else 1.0 - slip
                        fhi = 1.0 if _open(dim, w, I + eb, a, res) else 1.0 - slip
                        acc += (2.0 if ti.static(laplacian) else 1.0) * (
                            flo * flo * ve[f][k] + fhi * fhi * ve[lin(dim, I + eb, resf)][k])
                d = m + coef * acc
                if d <= min_diag:
                    m = 0.0
                    d = 0.0
            vf[fi] = m
            diag[fi] = d


@ti.kernel
def _hold(dim: ti.template(), u: ti.types.ndarray(), mask: ti.types.ndarray(), val: ti.types.ndarray(), resf: ivec3,
          diag: ti.types.ndarray()):
    """Held faces (a nozzle's mouth) take their value and leave the unknowns (Dirichlet)."""
    for f in range(ncells(dim, resf)):
        I = unlin(dim, f, resf)
        for a in ti.static(range(dim)):
            if mask[f * dim + a] != 0:
                u[I][a] = val[f * dim + a]
                diag[f * dim + a] = 0.0


@ti.func
def _corner(dim: ti.template(), lo):
    c = ti.Vector([0] * dim)
    for a in ti.static(range(dim)):
        c[a] = lo[a]
    return c


@ti.kernel
def _box(dim: ti.template(), diag: ti.types.ndarray(), resf: ivec3, box: ti.types.ndarray()):
    """The unknowns' bounding box in face indices: box[0:3] lowest, box[3:6] highest + 1."""
    for a in ti.static(range(3)):
        box[a] = 1 << 30
        box[3 + a] = 0
    for f in range(ncells(dim, resf)):
        I = unlin(dim, f, resf)
        for a in ti.static(range(dim)):
            if diag[f * dim + a] > 0.0:
                for b in ti.static(range(dim)):
                    ti.atomic_min(box[b], I[b])
                    ti.atomic_max(box[3 + b], I[b] + 1)


@ti.func
def _tangential(dim: ti.template(), x: ti.template(), w: ti.template(), I, a: ti.template(), b: ti.template(),
                res, resf, slip):
    """u_a(I) − u_a(I − e_b) across edge (a, b) at I, a missing (wall or collider) face replaced by its
    ghost: slip·(the face on the other side of the edge)."""
    J = I - unit(dim, b)
    hi_ok = _open(dim, w, I, a, res)
    lo_ok = _open(dim, w, J, a, res)
    u_hi = ti.cast(0.0, ti.f64)
    u_lo = ti.cast(0.0, ti.f64)
    if hi_ok:
        u_hi = x[_fidx(dim, I, a, resf)]
    if lo_ok:
        u_lo = x[_fidx(dim, J, a, resf)]
    if not hi_ok:
        u_hi = slip * u_lo
    if not lo_ok:
        u_lo = slip * u_hi
    return u_hi - u_lo


@ti.kernel
def _stress(dim: ti.template(), laplacian: ti.template(), x: ti.types.ndarray(), w: ti.types.ndarray(),
            vcm: ti.types.ndarray(), ve: ti.types.ndarray(), res: ivec3, resf: ivec3, slip: ti.f32,
            tc: ti.types.ndarray(), te: ti.types.ndarray(), lo: ivec3, cs: ivec3, es: ivec3):
    """Weighted stresses of the velocity x (in Δx-free differences): tc = 2μV ∂_a u_a at cells; at
    edges te[2k] (the lower axis's equation) and te[2k+1] (the upper's): μV(∂_b u_a + ∂_a u_b) for
    both (variational), 2μV ∂_b u_a and 2μV ∂_a u_b (component-wise Laplacian). Only the cells
    (box lo + [0, cs)) and edges (lo + [0, es)) around the unknowns are computed: no other is read."""
    for k in range(ncells(dim, cs)):
        I = _corner(dim, lo) + unlin(dim, k, cs)
        c = lin(dim, I, res)
        for a in ti.static(range(dim)):
            g = x[_fidx(dim, I + unit(dim, a), a, resf)] - x[_fidx(dim, I, a, resf)]
            tc[c][a] = 2.0 * ti.cast(vcm[c], ti.f64) * g
    for q in range(ncells(dim, es)):
        I = _corner(dim, lo) + unlin(dim, q, es)
        f = lin(dim, I, resf)
        for a in ti.static(range(dim)):
            for b in ti.static(range(dim)):
                if ti.static(a < b):
                    k = a + b - 1
                    ta = ti.cast(0.0, ti.f64)
                    tb = ti.cast(0.0, ti.f64)
                    if ve[f][k] > 0.0:
                        gab = _tangential(dim, x, w, I, a, b, res, resf, slip)
                        gba = _tangential(dim, x, w, I, b, a, res, resf, slip)
                        wk = ti.cast(ve[f][k], ti.f64)
                        if ti.static(laplacian):
                            ta = 2.0 * wk * gab
                            tb = 2.0 * wk * gba
                        else:
                            ta = wk * (gab + gba)
                            tb = ta
                    te[f][2 * k] = ta
                    te[f][2 * k + 1] = tb


@ti.kernel
def _apply(dim: ti.template(), rhs: ti.template(), x: ti.types.ndarray(), vf: ti.types.ndarray(), diag: ti.types.ndarray(),
           w: ti.types.ndarray(), tc: ti.types.ndarray(), te: ti.types.ndarray(), res: ivec3, resf: ivec3,
           slip: ti.f32, coef: ti.f64, out: ti.types.ndarray(), part: ti.types.ndarray(), lo: ivec3,
           fs: ivec3) -> ti.f64:
    """out ← (V_f + K) x on the unknowns, K x = coef·Σ (∂g/∂u_f)·T (the gradient of the dissipation);
    with `rhs`, out ← −K x (the right-hand side for x = u*). Only faces in the unknowns' box
    lo + [0, fs) are visited (out stays 0 elsewhere). Returns x·out (blocked sum)."""
    nf = ncells(dim, fs)
    nb = (nf + BLOCK - 1) // BLOCK
    for blk in range(nb):
        acc = ti.cast(0.0, ti.f64)
        for kk in range(blk * BLOCK, ti.min(nf, (blk + 1) * BLOCK)):
            I = _corner(dim, lo) + unlin(dim, kk, fs)
            f = lin(dim, I, resf)
            for a in ti.static(range(dim)):
                fi = f * dim + a
                y = ti.cast(0.0, ti.f64)
                if diag[fi] > 0.0:
                    e = unit(dim, a)
                    K = tc[lin(dim, I - e, res)][a] - tc[lin(dim, I, res)][a]
                    for b in ti.static(range(dim)):
                        if ti.static(b != a):
                            eb = unit(dim, b)
                            k = a + b - 1
                            comp = 2 * k if ti.static(a < b) else 2 * k + 1
                            flo = 1.0 if _open(dim, w, I - eb, a, res) else 1.0 - slip
                            fhi = 1.0 if _open(dim, w, I + eb, a, res) else 1.0 - slip
                            K += flo * te[f][comp] - fhi * te[lin(dim, I + eb, resf)][comp]
                    if ti.static(rhs):
                        y = -coef * K
                    else:
                        y = ti.cast(vf[fi], ti.f64) * x[fi] + coef * K
                out[fi] = y
                acc += x[fi] * y
        part[blk] = acc
    return block_total(part, nb)


@ti.kernel
def _gather(dim: ti.template(), u: ti.types.ndarray(), diag: ti.types.ndarray(), resf: ivec3,
            flat: ti.types.ndarray()) -> ti.f32:
    """The face velocity as a flat f64 vector; returns max |u| over the unknowns."""
    umax = 0.0
    for f in range(ncells(dim, resf)):
        I = unlin(dim, f, resf)
        for a in ti.static(range(dim)):
            flat[f * dim + a] = ti.cast(u[I][a], ti.f64)
            if diag[f * dim + a] > 0.0:
                ti.atomic_max(umax, ti.abs(u[I][a]))
    return umax


@ti.kernel
def _guess(prev: ti.types.ndarray(), diag: ti.types.ndarray(), scale: ti.f64, n: ti.i32, x0: ti.types.ndarray()):
    """The last substep's δ, scaled by dt/dt_prev, on today's unknowns (0 elsewhere: δ is 0 there)."""
    for i in range(n):
        v = ti.cast(0.0, ti.f64)
        if diag[i] > 0.0:
            v = scale * prev[i]
        x0[i] = v


@ti.kernel
def _keep(q: ti.types.ndarray(), n: ti.i32, prev: ti.types.ndarray()):
    for i in range(n):
        prev[i] = q[i]


@ti.kernel
def _scatter(dim: ti.template(), q: ti.types.ndarray(), diag: ti.types.ndarray(), resf: ivec3,
             u: ti.types.ndarray()):
    """u ← u* + δ on the unknowns."""
    for f in range(ncells(dim, resf)):
        I = unlin(dim, f, resf)
        for a in ti.static(range(dim)):
            if diag[f * dim + a] > 0.0:
                u[I][a] += ti.cast(q[f * dim + a], ti.f32)


# --- multigrid preconditioner: one scalar hierarchy per component -------------------------------
# The preconditioner is a V-cycle of each component's own block of V_f + K (its couplings to the
# same component's neighbours: 2μV_c along its axis, μV_e across, the latter ×2 for the Laplacian);
# the blocks are SPD, so the block-diagonal V-cycle is a fixed SPD operator, as CG needs. Coarse levels
# average the fine couplings across each coarse face and keep 4× the mean mass (the restriction
# carries 4/2^d: the couplings stay in the fine level's units), walls' ghost terms 2× the mean.

@ti.kernel
def _mg_fine(dim: ti.template(), laplacian: ti.template(), offs: ivec3, res: ivec3, resf: ivec3,
             vcm: ti.types.ndarray(), ve: ti.types.ndarray(), vf: ti.types.ndarray(), vdiag: ti.types.ndarray(),
             coef: ti.f32, mtype: ti.types.ndarray(), diag: ti.types.ndarray(), wlo: ti.types.ndarray(),
             mass: ti.types.ndarray(), extra: ti.types.ndarray()):
    for f in range(ncells(dim, resf)):
        I = unlin(dim, f, resf)
        for a in ti.static(range(dim)):
            o = offs[a] + f
            wl = ti.Vector([0.0] * dim)
            t = 0
            if vdiag[f * dim + a] > 0.0:
                t = 1
                for b in ti.static(range(dim)):
                    if I[b] >= 1:
                        J = I - unit(dim, b)
                        if vdiag[lin(dim, J, resf) * dim + a] > 0.0:
                            if ti.static(b == a):
                                wl[b] = 2.0 * coef * vcm[lin(dim, J, res)]
                            else:
                                wl[b] = (2.0 if ti.static(laplacian) else 1.0) * coef * ve[f][a + b - 1]
            mtype[o] = t
            wlo[o] = wl
            mass[o] = vf[f * dim + a] if t == 1 else 0.0
            diag[o] = vdiag[f * dim + a] if t == 1 else 0.0
    for f in range(ncells(dim, resf)):
        I = unlin(dim, f, resf)
        for a in ti.static(range(dim)):
            o = offs[a] + f
            e = 0.0
            if mtype[o] == 1:
                s = 0.0
                for b in ti.static(range(dim)):
                    s += wlo[o][b]
                    if I[b] + 1 < resf[b]:
                        s += wlo[offs[a] + lin(dim, I + unit(dim, b), resf)][b]
                e = ti.max(diag[o] - mass[o] - s, 0.0)
            extra[o] = e


@ti.kernel
def _mg_coarsen(dim: ti.template(), offf: ti.i32, resf: ivec3, offc: ti.i32, resc: ivec3, mtype: ti.types.ndarray(),
                diag: ti.types.ndarray(), wlo: ti.types.ndarray(), mass: ti.types.ndarray(), extra: ti.types.ndarray()):
    nch = 2.0 ** dim
    for c in range(ncells(dim, resc)):
        J = unlin(dim, c, resc)
        t = 0
        m = 0.0
        x = 0.0
        for o in ti.static(ti.grouped(ti.ndrange(*([2] * dim)))):
            I = 2 * J + o
            if inside(dim, I, resf):
                i = offf + lin(dim, I, resf)
                if mtype[i] == 1:
                    t = 1
                    m += mass[i]
                    x += extra[i]
        mtype[offc + c] = t
        mass[offc + c] = 4.0 * m / nch
        extra[offc + c] = 2.0 * x / nch
    for c in range(ncells(dim, resc)):
        J = unlin(dim, c, resc)
        wl = ti.Vector([0.0] * dim)
        if mtype[offc + c] == 1:
            for a in ti.static(range(dim)):
                if J[a] >= 1:
                    if mtype[offc + lin(dim, J - unit(dim, a), resc)] == 1:
                        s = 0.0
                        for o in ti.static(ti.grouped(ti.ndrange(*([2] * dim)))):
                            if ti.static(o[a] == 0):
                                I = 2 * J + o
                                if inside(dim, I, resf):
                                    s += wlo[offf + lin(dim, I, resf)][a]
                        wl[a] = s / (nch / 2.0)
        wlo[offc + c] = wl
    for c in range(ncells(dim, resc)):
        J = unlin(dim, c, resc)
        d = 0.0
        if mtype[offc + c] == 1:
            d = mass[offc + c] + extra[offc + c]
            for a in ti.static(range(dim)):
                d += wlo[offc + c][a]
                if J[a] + 1 < resc[a]:
                    d += wlo[offc + lin(dim, J + unit(dim, a), resc)][a]
        diag[offc + c] = d


@ti.kernel
def _to_mg(dim: ti.template(), r: ti.types.ndarray(), offs: ivec3, resf: ivec3, mtype: ti.types.ndarray(),
           mb: ti.types.ndarray()):
    _to_mg_body(dim, r, offs, mtype, mb, 0, ncells(dim, resf))


@ti.func
def _to_mg_body(dim: ti.template(), r: ti.template(), offs, mtype: ti.template(), mb: ti.template(), f0, f1):
    """The interleaved face vector r to the V-cycles' levels (one hierarchy per component), faces f0 ≤ f < f1."""
    for f in range(f0, f1):
        for a in ti.static(range(dim)):
            o = offs[a] + f
            mb[o] = ti.cast(r[f * dim + a], ti.f32) if mtype[o] == 1 else 0.0


@ti.kernel
def _from_mg(dim: ti.template(), mx: ti.types.ndarray(), offs: ivec3, resf: ivec3, mtype: ti.types.ndarray(),
             r: ti.types.ndarray(), z: ti.types.ndarray(), part: ti.types.ndarray()) -> ti.f64:
    return _from_mg_body(dim, mx, offs, mtype, r, z, part, 0, ncells(dim, resf))


@ti.func
def _from_mg_body(dim: ti.template(), mx: ti.template(), offs, mtype: ti.template(), r: ti.template(),
                  z: ti.template(), part: ti.template(), f0, f1):
    """z ← the V-cycles' result (interleaved again) on the faces f0 ≤ f < f1; returns r·z there."""
    nb = (f1 - f0 + BLOCK - 1) // BLOCK
    for blk in range(nb):
        acc = ti.cast(0.0, ti.f64)
        for f in range(f0 + blk * BLOCK, ti.min(f1, f0 + (blk + 1) * BLOCK)):
            for a in ti.static(range(dim)):
                o = offs[a] + f
                zz = ti.cast(0.0, ti.f64)
                if mtype[o] == 1:
                    zz = ti.cast(mx[o], ti.f64)
                z[f * dim + a] = zz
                acc += r[f * dim + a] * zz
        part[blk] = acc
    return block_total(part, nb)


@ti.kernel
def _mu_splat(dim: ti.template(), x: ti.types.ndarray(), m: ti.types.ndarray(), fl: ti.types.ndarray(), n: ti.i32,
              table: ti.types.ndarray(), res: ivec3, dx: ti.f32, acc: ti.types.ndarray(), cnt: ti.types.ndarray()):
    """Σ m·μ and Σ m of the particles in each cell (bubbles and removed particles have no mass)."""
    for c in range(ncells(dim, res)):
        acc[c] = 0.0
        cnt[c] = 0.0
    for p in range(n):
        if m[p] > 0.0:
            c = lin(dim, cell_of(dim, x[p], dx, res), res)
            k = (fl[p] & LIQUID_MASK) >> LIQUID_SHIFT
            ti.atomic_add(acc[c], m[p] * table[k])
            ti.atomic_add(cnt[c], m[p])


@ti.kernel
def _mu_fill(dim: ti.template(), acc: ti.types.ndarray(), cnt: ti.types.ndarray(), default: ti.f32, res: ivec3,
             mu: ti.types.ndarray()):
    """μ of a cell = the mass-weighted mean of its particles' μ; an empty cell (air, the surface's
    ghost side, which edge weights and fractions still read) takes the mean of its neighbours that
    hold liquid, else the material's."""
    for c in range(ncells(dim, res)):
        if cnt[c] > 0.0:
            mu[c] = acc[c] / cnt[c]
        else:
            I = unlin(dim, c, res)
            s = 0.0
            k = 0.0
            for o in ti.grouped(ti.ndrange(*([3] * dim))):
                J = I + o - 1
                if inside(dim, J, res):
                    j = lin(dim, J, res)
                    if cnt[j] > 0.0:
                        s += acc[j] / cnt[j]
                        k += 1.0
            mu[c] = s / k if k > 0.0 else default


def fourier_number(nu: float, dx: float, duration: float) -> float:
    """Grid Fourier number ν·T/Δx²: how many cells² momentum diffuses over the scene's duration T."""
    return nu * duration / (dx * dx)


def needed(params, nu: float, dx: float, duration: float) -> tuple[bool, str]:
    """Whether the viscous solve runs, and why (SPEC §11: model only what a scene needs).

    Viscosity matters when momentum diffuses across a sizeable part of a cell during the scene,
    ν·T/Δx² ≥ `auto_fourier` (0.1: ~⅓ of a cell); below that the solver's own grid-scale
    smoothing dominates and the solve would change nothing visible."""
    fo = fourier_number(nu, dx, duration)
    if params.enabled == "true":
        return True, f"viscosity.enabled=true (ν·T/Δx² = {fo:.3g})"
    if params.enabled == "false":
        return False, f"viscosity.enabled=false (ν·T/Δx² = {fo:.3g})"
    on = nu > 0 and fo >= params.auto_fourier
    return on, (f"auto: ν·T/Δx² = {nu:.3g} m²/s × {duration:.3g} s / ({dx:.3g} m)² = {fo:.3g} "
                f"{'≥' if on else '<'} {params.auto_fourier:g}")


class ViscositySolver:
    """The viscous step on one grid: weights, operator and CG, allocated once."""

    def __init__(self, grid, params, atomic_backend: bool = False):
        self.grid, self.params, self.dim = grid, params, grid.dim
        self.atomic = atomic_backend  # a GPU: the V-cycle runs one thread per cell
        res = grid.res3
        self.resf = tuple(r + 1 for r in grid.res) + (1,) * (3 - grid.dim)
        ncf = int(np.prod(self.resf))
        n = ncf * self.dim
        ne = 1 if self.dim == 2 else 3
        self.vol = ti.ndarray(ti.f32, grid.nc)        # density level set ρ ∈ [0, 1] at cell centres
        self.mu = ti.ndarray(ti.f32, grid.nc)         # dynamic viscosity at cell centres (Pa·s)
        self.vcm = ti.ndarray(ti.f32, grid.nc)        # μ·V at cell centres (diagonal stress weight)
        self.ve = ti.Vector.ndarray(ne, ti.f32, ncf)  # μ·V at edges (off-diagonal stress weight)
        self.vf = ti.ndarray(ti.f32, n)               # face mass weight V_f (0: not an unknown)
        self.diag = ti.ndarray(ti.f32, n)             # diagonal of V_f + K (Jacobi)
        self.tc = ti.Vector.ndarray(self.dim, ti.f64, grid.nc)  # cell stresses
        self.te = ti.Vector.ndarray(2 * ne, ti.f64, ncf)        # edge stresses, per equation
        self.ustar = ti.ndarray(ti.f64, n)            # u* as a flat vector
        self.hold_mask = ti.ndarray(ti.i32, n)        # 1: face held at hold_val (a nozzle's mouth)
        self.hold_val = ti.ndarray(ti.f32, n)         # the held faces' velocity (m/s)
        self.n_held = 0
        self._boxbuf = ti.ndarray(ti.i32, 6)
        self.table = None  # per-liquid viscosities (set_viscosity with a list)
        self.active = True
        self.use_box = True  # visit only the unknowns' bounding box (a pour fills a few % of the grid)
        self.use_span = True  # CG's vector updates only on the flat range that holds the box (same result)
        self.cg = PCG(n, parallel=True)
        # one multigrid hierarchy per component, all in one flat array (kernels compile once)
        self.mg_levels, off = [], 0
        for a in range(self.dim):
            lv, off = hierarchy(list(self.resf[:self.dim]), off, dim=self.dim)
            self.mg_levels.append(lv)
        self.mg_offs = tuple(lv[0][0] for lv in self.mg_levels) + (0,) * (3 - self.dim)
        self.mg_rows = ActiveRows(*self.mg_levels)  # the rows the V-cycles visit, one hierarchy per component
        self.mg_mtype = ti.ndarray(ti.i32, off)
        self.mg_diag = ti.ndarray(ti.f32, off)
        self.mg_wlo = ti.Vector.ndarray(self.dim, ti.f32, off)
        self.mg_mass = ti.ndarray(ti.f32, off)
        self.mg_extra = ti.ndarray(ti.f32, off)
        self.mg_x, self.mg_b, self.mg_r = (ti.ndarray(ti.f32, off) for _ in range(3))
        self.n = n
        self._res = res
        self._prev = ti.ndarray(ti.f64, n)   # the last solve's δ (warm start)
        self._x0 = ti.ndarray(ti.f64, n)
        self._prev_dt = 0.0
        self.last = dict(iters=0, residual=0.0, converged=True)

    def _unknown_box(self, diag=None) -> tuple[tuple, tuple]:
        """Bounding box [lo, hi) of the unknown faces, those with diag > 0 (this solve's diagonal, or
        the coupled solve's 1/V), padded to 3 axes; the whole grid if `use_box` is off (the A/B
        switch of the benchmark)."""
        if not self.use_box:
            return (0, 0, 0), tuple(self.resf)
        _box(self.dim, self.diag if diag is None else diag, self.resf, self._boxbuf)
        b = self._boxbuf.to_numpy()
        lo, hi = [int(v) for v in b[:3]], [int(v) for v in b[3:]]
        for a in range(self.dim, 3):
            lo[a], hi[a] = 0, 1
        if any(h <= l for l, h in zip(lo, hi)):
            return (0, 0, 0), (0, 0, 0)
        return tuple(lo), tuple(hi)

    def _loop_boxes(self, res_c, diag=None) -> tuple:
        """The unknown faces' box [flo, fhi), its size fs, and the strain samples the unknowns read: the
        box grown by one, from slo, cs cells and es edges (clipped to the grid of res_c cells)."""
        flo, fhi = self._unknown_box(diag)
        fs = tuple(h - l for l, h in zip(flo, fhi))
        slo = tuple(max(v - 1, 0) for v in flo)
        cs = tuple(max(min(h + 1, res_c[a]) - slo[a], 0) for a, h in enumerate(fhi))
        es = tuple(max(min(h + 1, self.resf[a]) - slo[a], 0) for a, h in enumerate(fhi))
        return flo, fhi, fs, slo, cs, es

    def set_hold(self, idx=None, val=None) -> None:
        """Hold these flat face indices at these velocities in every solve (None: hold nothing)."""
        mask = np.zeros(self.n, np.int32)
        vals = np.zeros(self.n, np.float32)
        if idx is not None and len(idx):
            mask[idx] = 1
            vals[idx] = val
        self.hold_mask.from_numpy(mask)
        self.hold_val.from_numpy(vals)
        self.n_held = int(mask.sum())

    def set_viscosity(self, mu) -> None:
        """One μ (Pa·s) everywhere, or a table of the scene's viscosities (`Scene.viscosities`): then
        `from_particles` sets each cell's μ from the particles in it before every solve."""
        if np.ndim(mu) == 0:
            self.table = None
            self.mu.fill(float(mu))
            self.active = float(mu) > 0.0  # μ = 0: nothing to solve (and no projection before it)
            return
        t = np.zeros(16, np.float32)
        t[:len(mu)] = mu
        self.table = ti.ndarray(ti.f32, 16)
        self.table.from_numpy(t)
        self.default_mu = float(mu[0])
        self._acc = ti.ndarray(ti.f32, self.grid.nc)
        self._cnt = ti.ndarray(ti.f32, self.grid.nc)
        self.active = max(mu) > 0.0

    def from_particles(self, p) -> None:
        """Per-liquid μ (SPEC §11, variable μ): each cell takes the mass-weighted mean μ of its particles
        (nearest cell, so an interface between two liquids stays a cell sharp)."""
        if self.table is None or p.n == 0:
            return
        g = self.grid
        _mu_splat(self.dim, p.x, p.m, p.flags, p.n, self.table, g.res3, g.dx, self._acc, self._cnt)
        _mu_fill(self.dim, self._acc, self._cnt, self.default_mu, g.res3, self.mu)

    def _slip(self) -> float:
        return 1.0 if self.params.wall_slip else -1.0

    def solve(self, dt: float, density: float) -> dict:
        """u ← argmin of the viscous energy (in place on grid.u); returns iterations and residual."""
        g, prm, dim = self.grid, self.params, self.dim
        lap = prm.method == "laplacian"
        slip = self._slip()
        coef = dt / (density * g.dx * g.dx)
        _fractions(dim, g.rho, g.solid_cell, g.res3, self.vol)
        _weights(dim, lap, self.vol, g.rho, g.solid_cell, self.mu, g.w, g.res3, self.resf, slip, int(prm.film_drag), coef,
                 MIN_DIAG, self.vcm, self.ve, self.vf, self.diag)
        if self.n_held:
            _hold(dim, g.u, self.hold_mask, self.hold_val, self.resf, self.diag)
        umax = float(_gather(dim, g.u, self.diag, self.resf, self.ustar))
        cg = self.cg
        flo, fhi, fs, slo, cs, es = self._loop_boxes(g.res3)  # stresses the unknowns read: the box grown by one
        cg.b.fill(0.0)
        cg.As.fill(0.0)  # never written outside the box: CG's updates there must see zeros
        _stress(dim, lap, self.ustar, g.w, self.vcm, self.ve, g.res3, self.resf, slip, self.tc, self.te, slo, cs, es)
        _apply(dim, True, self.ustar, self.vf, self.diag, g.w, self.tc, self.te, g.res3, self.resf, slip, coef, cg.b,
               cg.part, flo, fs)

        def apply(s, As):
            _stress(dim, lap, s, g.w, self.vcm, self.ve, g.res3, self.resf, slip, self.tc, self.te, slo, cs, es)
            return float(_apply(dim, False, s, self.vf, self.diag, g.w, self.tc, self.te, g.res3, self.resf, slip, coef,
                                As, cg.part, flo, fs))

        if prm.preconditioner == "multigrid":
            _mg_fine(dim, lap, self.mg_offs, g.res3, self.resf, self.vcm, self.ve, self.vf, self.diag, coef,
                     self.mg_mtype, self.mg_diag, self.mg_wlo, self.mg_mass, self.mg_extra)
            for lv in self.mg_levels:
                for (of, rf), (oc, rc) in zip(lv[:-1], lv[1:]):
                    _mg_coarsen(dim, of, rf, oc, rc, self.mg_mtype, self.mg_diag, self.mg_wlo, self.mg_mass,
                                self.mg_extra)
            self.mg_rows.build(self.mg_mtype, self.mg_x, self.mg_r)
        arrays = (self.mg_mtype, self.mg_diag, self.mg_wlo, self.mg_x, self.mg_b, self.mg_r)

        # the flat range [lo, hi) of face entries f·dim + a that holds the box: CG's vector updates visit only it
        # (the rope's box spans its planes in full; still 1.6 of 5.6 ms per iteration went to all n faces)
        rf = self.resf
        span = (0, 0)
        if not self.use_span:
            span = (0, self.n)
        elif all(h > l for l, h in zip(flo, fhi)):
            first = flo[0] + rf[0] * (flo[1] + rf[1] * flo[2])
            last = (fhi[0] - 1) + rf[0] * ((fhi[1] - 1) + rf[1] * (fhi[2] - 1))
            span = (first * dim, (last + 1) * dim)

        def precond(r, r32, z):
            if prm.preconditioner == "jacobi":
                return jacobi(True, r, self.diag, z, self.n, cg.part, span)
            _to_mg(dim, r, self.mg_offs, self.resf, self.mg_mtype, self.mg_b)
            vcycle(dim, arrays, MG_PARALLEL_CELLS, MG_SMOOTH, MG_OMEGA, MG_COARSE_SWEEPS, self.mg_rows, gs=True,
                   flat=self.atomic)
            return float(_from_mg(dim, self.mg_x, self.mg_offs, self.resf, self.mg_mtype, r, z, cg.part))

        tol = prm.tol * max(umax, 1e-6)
        x0 = None
        if prm.warm_start and self._prev_dt > 0.0:
            # SPEC §11 warm start: a pour's viscous change δ per substep is nearly steady (the rope's
            # stress carrying its weight, ∝ dt), so the last one is a far better guess than 0
            _guess(self._prev, self.diag, dt / self._prev_dt, self.n, self._x0)
            x0 = self._x0
        iters, res = cg.solve(apply, precond, tol, prm.max_iters, x0=x0,
                              span=span if prm.preconditioner == "jacobi" else None)
        if not math.isfinite(res):
            from .errors import SimulationError
            raise SimulationError("viscous solve diverged (residual is not finite). Hint: check "
                                  "material.viscosity and the scene's velocities")
        _scatter(dim, cg.q, self.diag, self.resf, g.u)
        if prm.warm_start:
            _keep(cg.q, self.n, self._prev)
            self._prev_dt = float(dt)
        self.last = dict(iters=iters, residual=res, converged=res <= tol)
        return self.last
