"""Pressure and viscosity in one solve: Variational Stokes (SPEC §11; Larionov, Batty & Bridson 2017).

The split step (pressure, then viscosity, then pressure) enforces the free surface's two conditions
apart: the viscous solve makes the surface traction-free, the projection puts σκ there, while the
physics balances them together, −q + 2μ∂_n u_n = σκ. In Stokes flow that balance is the motion:
the split relaxes an overdamped drop 10 % slow at 8 cells (this one within 1.2 %) and does not coil a
rope (Larionov et al.). Here
one minimisation over the face velocities u,

    ½ Σ_f V_f (u_f − u*_f)² + ½ Σ_s k_s (L u)_s²    subject to   Σ_faces ±w u = c·Δx in liquid cells,

L the strain samples of the viscous solve (viscosity.py: ∂_a u_a at cells, ∂_b u_a + ∂_a u_b at
edges, Δx-free differences, walls by their ghosts), k_s = dt/(ρΔx²)·(2μV at cells, μV at edges),
V_f the faces' liquid fractions. With the stress τ = k ⊙ L u and the pressure q as multipliers, u
is eliminated (its block is the diagonal V_f):

    u = u** − V⁻¹ Jᵀ y,    y = (τ, q),    J = (L; Gᵀ),    (J V⁻¹ Jᵀ + diag(k⁻¹, 0)) y = J u** + (0; c·Δx),

an SPD system in y (`viscosity.stokes_solver=cg`: Jacobi-preconditioned CG, the reference; ~1200
iterations a substep on the honey scene, which it often ended unconverged at 2000). The default keeps u
and solves the saddle point in (δ = u − u*, q) by MINRES with a block-diagonal V-cycle preconditioner
(`_q_rows`'s block comment): 60–90 iterations there, 13.6× faster than the dual, the same velocities
(test). G is the pressure gradient on faces, w(q_I − q_{I−e});
the air cells' pressure is the known σκ (surface tension's jump), moved into u** = u* − V⁻¹·(its
force). The liquid fraction V_f plays the ghost-fluid θ at the surface (both are the liquid's share
of the span between the two cell centres for a flat surface), floored at pressure.theta_min; every
open face that a stress weight or a liquid cell touches is an unknown (air faces with the floor's
small mass: they follow the liquid's strain, as the zero-mass faces of the viscous solve do).
q is in the pressure solve's units, q = p·dt/(ρΔx).
"""
import math

import numpy as np
import taichi as ti

from . import viscosity as visc
from .funcs import block_total, face_exists, ivec3, lin, ncells, unit, unlin
from .grid import AIR, LIQUID, SOLID
from .linsolve import PCG, jacobi
from .linsolve.minres import MINRES
from .linsolve.multigrid import vcycle
from .linsolve.cg import BLOCK
from .pressure import _kappa_gamma
from .viscosity import _corner, _edge_ok, _fidx, _mg_coarsen, _mg_fine, _open, _tangential

# The mass of an air face inside a stress stencil (× its open fraction): the viscous solve's optimum
# gives such faces no mass; the dual system needs some. A rotating blob lost 11.7, 1.4, 0.31 % of its
# angular momentum per revolution with 0.1, 0.01, 0.001 (and CG took 0.7, 1, 1.6× the iterations).
FLOOR_AIR = 1e-3
PREC_MASS_FLOOR = 1.0  # the preconditioner's smallest face mass (× open fraction): see _velocity_masses
RMS_TOL = 1.0  # MINRES stops at an RMS velocity error of RMS_TOL·tol·max|u| (its estimate, see _solve_primal)


@ti.kernel
def _faces(dim: ti.template(), ctype: ti.types.ndarray(), rho: ti.types.ndarray(), kappa: ti.types.ndarray(),
           jump: ti.f32, w: ti.types.ndarray(), vf: ti.types.ndarray(), vdiag: ti.types.ndarray(),
           hold: ti.types.ndarray(), floor: ti.f32, floor_air: ti.f32, res: ivec3, resf: ivec3,
           minv: ti.types.ndarray(),
           pmask: ti.types.ndarray(), ustar: ti.types.ndarray()):
    """Inverse face masses, the pressure unknowns, and u** = u* − V⁻¹·(the known air pressure's
    force) in place on the flat u*."""
    for f in range(ncells(dim, resf)):
        I = unlin(dim, f, resf)
        for a in ti.static(range(dim)):
            fi = _fidx(dim, I, a, resf)
            m = 0.0
            if _open(dim, w, I, a, res) and hold[fi] == 0:
                e = unit(dim, a)
                lo_liq = False
                hi_liq = False
                if I[a] >= 1:
                    lo_liq = ctype[lin(dim, I - e, res)] == LIQUID
                if I[a] < res[a]:
                    hi_liq = ctype[lin(dim, I, res)] == LIQUID
                if vf[fi] > 0.0:
                    m = 1.0 / ti.max(vf[fi], floor * w[I][a])
                elif vdiag[fi] > 0.0 or lo_liq or hi_liq:
                    m = 1.0 / (floor_air * w[I][a])
            minv[fi] = m
    for c in range(ncells(dim, res)):
        I = unlin(dim, c, res)
        d = 0.0
        wet = False  # a face of the cell holds liquid (V_f > 0)
        if ctype[c] == LIQUID:
            for a in ti.static(range(dim)):
                e = unit(dim, a)
                for side in ti.static(range(2)):
                    F = I + e * side
                    if _open(dim, w, F, a, res):
                        fi = _fidx(dim, F, a, resf)
                        d += w[F][a] * w[F][a] * minv[fi]
                        if vf[fi] > 0.0:
                            wet = True
        # a liquid cell none of whose faces holds liquid is a droplet below the grid's scale (a few
        # particles at a rope's tip): its pressure, pushed by σκ through faces of the floor's mass 10⁻³,
        # drove 24 m/s into a 0.05 m/s honey rope; it has none here and moves with the stress around it
        pmask[c] = 1 if d > 0.0 and wet else 0
    for f in range(ncells(dim, resf)):
        I = unlin(dim, f, resf)
        for a in ti.static(range(dim)):
            fi = _fidx(dim, I, a, resf)
            if minv[fi] > 0.0 and I[a] >= 1 and I[a] < res[a]:
                e = unit(dim, a)
                cl = lin(dim, I - e, res)
                cr = lin(dim, I, res)
                g = 0.0  # w·(q_hi − q_lo) of the known side(s): the air's pressure is σκ_Γ
                if pmask[cl] == 1 and pmask[cr] == 0 and ctype[cr] == AIR:
                    g = w[I][a] * jump * _kappa_gamma(rho[cl], rho[cr], kappa[cl], kappa[cr])
                elif pmask[cr] == 1 and pmask[cl] == 0 and ctype[cl] == AIR:
                    g = -w[I][a] * jump * _kappa_gamma(rho[cr], rho[cl], kappa[cr], kappa[cl])
                ustar[fi] -= ti.cast(minv[fi] * g, ti.f64)


@ti.kernel
def _jt(dim: ti.template(), y: ti.types.ndarray(), minv: ti.types.ndarray(), w: ti.types.ndarray(),
        vcm: ti.types.ndarray(), ve: ti.types.ndarray(), pmask: ti.types.ndarray(), res: ivec3, resf: ivec3,
        slip: ti.f32, oe: ti.i32, op: ti.i32, h: ti.types.ndarray(), lo: ivec3, fs: ivec3):
    _jt_body(dim, y, minv, w, vcm, ve, pmask, res, resf, slip, oe, op, h, lo, fs)


@ti.func
def _jt_body(dim: ti.template(), y: ti.template(), minv: ti.template(), w: ti.template(), vcm: ti.template(),
             ve: ti.template(), pmask: ti.template(), res, resf, slip, oe, op, h: ti.template(), lo, fs):
    """h ← V⁻¹ Jᵀ y on the unknown faces (in the box lo + [0, fs)): the stresses' divergence (the
    transpose of the strain samples, walls' ghosts included, as viscosity._apply) plus G q."""
    ne = 1 if ti.static(dim == 2) else 3
    for kk in range(ncells(dim, fs)):
        I = _corner(dim, lo) + unlin(dim, kk, fs)
        f = lin(dim, I, resf)
        for a in ti.static(range(dim)):
            fi = f * dim + a
            out = ti.cast(0.0, ti.f64)
            if minv[fi] > 0.0:
                e = unit(dim, a)
                cl = lin(dim, I - e, res)
                cr = lin(dim, I, res)
                if vcm[cl] > 0.0:
                    out += y[cl * dim + a]
                if vcm[cr] > 0.0:
                    out -= y[cr * dim + a]
                for b in ti.static(range(dim)):
                    if ti.static(b != a):
                        eb = unit(dim, b)
                        k = a + b - 1
                        flo = 1.0 if _open(dim, w, I - eb, a, res) else 1.0 - slip
                        fhi = 1.0 if _open(dim, w, I + eb, a, res) else 1.0 - slip
                        fu = lin(dim, I + eb, resf)
                        if ve[f][k] > 0.0:
                            out += flo * y[oe + f * ne + k]
                        if ve[fu][k] > 0.0:
                            out -= fhi * y[oe + fu * ne + k]
                qd = ti.cast(0.0, ti.f64)
                if pmask[cr] == 1:
                    qd += y[op + cr]
                if pmask[cl] == 1:
                    qd -= y[op + cl]
                out += w[I][a] * qd
                out *= minv[fi]
            h[fi] = out


@ti.kernel
def _j(dim: ti.template(), rhs: ti.template(), h: ti.types.ndarray(), y: ti.types.ndarray(),
       vcm: ti.types.ndarray(), ve: ti.types.ndarray(), w: ti.types.ndarray(), pmask: ti.types.ndarray(),
       res: ivec3, resf: ivec3, slip: ti.f32, coef: ti.f64, target: ti.f64, oe: ti.i32, op: ti.i32,
       out: ti.types.ndarray(), lo: ivec3, cs: ivec3, es: ivec3):
    _j_body(dim, rhs, False, h, y, vcm, ve, w, pmask, res, resf, slip, coef, target, oe, op, out, lo, cs, es)


@ti.func
def _j_body(dim: ti.template(), rhs: ti.template(), kscale: ti.template(), h: ti.template(), y: ti.template(),
            vcm: ti.template(), ve: ti.template(), w: ti.template(), pmask: ti.template(), res, resf, slip, coef,
            target, oe, op, out: ti.template(), lo, cs, es):
    """out ← J h + diag(k⁻¹, 0) y (the operator, after _jt); with `rhs`, out ← J h + (0; target)
    for h = u** (the right-hand side); `kscale`: the strain samples × k, the stresses K L h (the
    primal form's, see _q_rows). Only the samples in the boxes lo + [0, cs) (cells) and
    lo + [0, es) (edges) are visited; the others are not unknowns and stay 0."""
    ne = 1 if ti.static(dim == 2) else 3
    for kk in range(ncells(dim, cs)):
        I = _corner(dim, lo) + unlin(dim, kk, cs)
        c = lin(dim, I, res)
        for a in ti.static(range(dim)):
            v = ti.cast(0.0, ti.f64)
            if vcm[c] > 0.0:
                v = h[_fidx(dim, I + unit(dim, a), a, resf)] - h[_fidx(dim, I, a, resf)]
                if ti.static(not rhs):
                    v += y[c * dim + a] / (coef * 2.0 * ti.cast(vcm[c], ti.f64))
            if ti.static(kscale):
                v = v * (coef * 2.0 * ti.cast(vcm[c], ti.f64))
            out[c * dim + a] = v
        v = ti.cast(0.0, ti.f64)
        if pmask[c] == 1:
            for a in ti.static(range(dim)):
                e = unit(dim, a)
                v += w[I][a] * h[_fidx(dim, I, a, resf)] - w[I + e][a] * h[_fidx(dim, I + e, a, resf)]
            if ti.static(rhs):
                v += target
        out[op + c] = v
    for q in range(ncells(dim, es)):
        I = _corner(dim, lo) + unlin(dim, q, es)
        f = lin(dim, I, resf)
        for a in ti.static(range(dim)):
            for b in ti.static(range(dim)):
                if ti.static(a < b):
                    k = a + b - 1
                    v = ti.cast(0.0, ti.f64)
                    if ve[f][k] > 0.0 and _edge_ok(dim, I, a, b, res):
                        v = _tangential(dim, h, w, I, a, b, res, resf, slip) + \
                            _tangential(dim, h, w, I, b, a, res, resf, slip)
                        if ti.static(not rhs):
                            v += y[oe + f * ne + k] / (coef * ti.cast(ve[f][k], ti.f64))
                    if ti.static(kscale):
                        v = v * (coef * ti.cast(ve[f][k], ti.f64))
                    out[oe + f * ne + k] = v


@ti.func
def _tdiag(dim: ti.template(), minv: ti.template(), w: ti.template(), I, a: ti.template(), b: ti.template(),
           res, resf, slip):
    """Σ (∂g/∂u_f)²/V_f of the difference g = u_a(I) − u_a(I − e_b) across an edge (ghosts: slip·u)."""
    J = I - unit(dim, b)
    hi_ok = _open(dim, w, I, a, res)
    lo_ok = _open(dim, w, J, a, res)
    d = 0.0
    if hi_ok and lo_ok:
        d = minv[_fidx(dim, I, a, resf)] + minv[_fidx(dim, J, a, resf)]
    elif hi_ok:
        d = (1.0 - slip) * (1.0 - slip) * minv[_fidx(dim, I, a, resf)]
    elif lo_ok:
        d = (1.0 - slip) * (1.0 - slip) * minv[_fidx(dim, J, a, resf)]
    return d


@ti.kernel
def _diag(dim: ti.template(), minv: ti.types.ndarray(), vcm: ti.types.ndarray(), ve: ti.types.ndarray(),
          w: ti.types.ndarray(), pmask: ti.types.ndarray(), res: ivec3, resf: ivec3, slip: ti.f32, coef: ti.f32,
          oe: ti.i32, op: ti.i32, d: ti.types.ndarray()):
    """The operator's diagonal (Jacobi), 0 on the samples that are not unknowns."""
    ne = 1 if ti.static(dim == 2) else 3
    for c in range(ncells(dim, res)):
        I = unlin(dim, c, res)
        for a in ti.static(range(dim)):
            v = 0.0
            if vcm[c] > 0.0:
                v = minv[_fidx(dim, I + unit(dim, a), a, resf)] + minv[_fidx(dim, I, a, resf)] + \
                    1.0 / (coef * 2.0 * vcm[c])
            d[c * dim + a] = v
        v = 0.0
        if pmask[c] == 1:
            for a in ti.static(range(dim)):
                e = unit(dim, a)
                v += w[I][a] * w[I][a] * minv[_fidx(dim, I, a, resf)] + \
                    w[I + e][a] * w[I + e][a] * minv[_fidx(dim, I + e, a, resf)]
        d[op + c] = v
    for f in range(ncells(dim, resf)):
        I = unlin(dim, f, resf)
        for a in ti.static(range(dim)):
            for b in ti.static(range(dim)):
                if ti.static(a < b):
                    k = a + b - 1
                    v = 0.0
                    if ve[f][k] > 0.0 and _edge_ok(dim, I, a, b, res):
                        v = _tdiag(dim, minv, w, I, a, b, res, resf, slip) + \
                            _tdiag(dim, minv, w, I, b, a, res, resf, slip) + 1.0 / (coef * ve[f][k])
                    d[oe + f * ne + k] = v


@ti.kernel
def _dot(x: ti.types.ndarray(), y: ti.types.ndarray(), n: ti.i32, part: ti.types.ndarray()) -> ti.f64:
    nb = (n + BLOCK - 1) // BLOCK
    for blk in range(nb):
        acc = ti.cast(0.0, ti.f64)
        for c in range(blk * BLOCK, ti.min(n, (blk + 1) * BLOCK)):
            acc += x[c] * y[c]
        part[blk] = acc
    return block_total(part, nb)


@ti.kernel
def _update(dim: ti.template(), ustar: ti.types.ndarray(), h: ti.types.ndarray(), minv: ti.types.ndarray(),
            pmask: ti.types.ndarray(), w: ti.types.ndarray(), res: ivec3, resf: ivec3, u: ti.types.ndarray(),
            valid: ti.types.ndarray()):
    """u ← u** − V⁻¹Jᵀy on the unknowns; closed faces 0; faces between two air cells become invalid
    until extrapolated, as the projection leaves them (their small floor mass made them follow the
    liquid's strain inside the solve; G2P must not read them: at FLIP α = 1 a capillary wave grew)."""
    for f in range(ncells(dim, resf)):
        I = unlin(dim, f, resf)
        for a in ti.static(range(dim)):
            if face_exists(dim, I, a, res):
                fi = _fidx(dim, I, a, resf)
                if not _open(dim, w, I, a, res):
                    u[I][a] = 0.0
                    valid[I][a] = 1
                else:
                    if minv[fi] > 0.0:
                        u[I][a] = ti.cast(ustar[fi] - h[fi], ti.f32)
                    e = unit(dim, a)
                    near = False
                    if I[a] >= 1:
                        near = pmask[lin(dim, I - e, res)] == 1
                    if I[a] < res[a]:
                        near = near or pmask[lin(dim, I, res)] == 1
                    valid[I][a] = 1 if near else 0


@ti.kernel
def _pressure_out(dim: ti.template(), y: ti.types.ndarray(), pmask: ti.types.ndarray(), op: ti.i32, res: ivec3,
                  q: ti.types.ndarray(), mtype: ti.types.ndarray(), ctype: ti.types.ndarray()):
    """The pressure (q units) and cell types into the projection's arrays, for diagnostics."""
    for c in range(ncells(dim, res)):
        q[c] = ti.cast(y[op + c], ti.f32) if pmask[c] == 1 else 0.0
        mtype[c] = LIQUID if pmask[c] == 1 else ctype[c]


# --- the primal form: MINRES on the saddle point of (δ, q) ----------------------------------------
# The same minimisation with u's constraint kept: δ = u − u* on the unknown faces and q solve
#     [A  G] [δ]   [−LᵀK L u* − g   ]
#     [Gᵀ 0] [q] = [−(Gᵀu* + cΔx)],   A = V + LᵀKL, g = the known air pressure's force,
# (from u*, not u** = u* − V⁻¹g: at an air face of mass 10⁻³, u** is 10³·g, and u = u** + δ lost
# the velocity to cancellation: 2× max|u| off at a residual of 10⁻⁸ on a honey rope),
# built from the dual's own J and Jᵀ kernels (the same discretisation; y = (K L u, q)). Its
# preconditioner is block diagonal (Elman, Silvester & Wathen 2014): one Gauss–Seidel V-cycle per
# velocity component on A's own blocks (viscosity.py's hierarchy), and for the Schur complement
# GᵀA⁻¹G the Cahouet–Chabard inverse P⁻¹ + 2ν̂: on a gradient field A acts as 1 + 2ν̂k²
# (ν̂ = dt·μ/(ρΔx²)), so GᵀA⁻¹G ≈ k²/(1 + 2ν̂k²), whose inverse is 1/k² + 2ν̂ — the pressure's
# V-cycle (P = GᵀV⁻¹G) where inertia rules, the identity times 2ν̂ where viscosity does (2ν̂ per cell
# as `_schur_viscous` estimates it, ≈ 0 beside air faces). The preconditioner's face masses are
# floored (`_velocity_masses`). MINRES 60–90 iterations a substep on the honey scene (21×48×21).

@ti.func
def _q_rows(rhs: ti.template(), t: ti.template(), x: ti.template(), pmask: ti.template(), op, nu,
           out: ti.template(), c0, c1):
    """After _j_body (with `kscale`: t's strain samples are already the stresses K ⊙ L u): the
    pressure rows' Gᵀu go to out's q part (negated for the right-hand side; 0 where a cell has no
    unknown, so that MINRES's vectors hold 0 on what is not an unknown) and make room for x's q
    (0 for the rhs); over the cells c0 ≤ c < c1 (every cell holding an unknown)."""
    for c in range(c0, c1):
        g = t[op + c]
        o = ti.cast(0.0, ti.f64)
        q = ti.cast(0.0, ti.f64)
        if pmask[c] == 1:
            o = -g if ti.static(rhs) else g
            if ti.static(not rhs):
                q = x[nu + c]
        out[nu + c] = o
        t[op + c] = q


@ti.func
def _primal_u(rhs: ti.template(), x: ti.template(), h: ti.template(), minv: ti.template(), u0: ti.template(),
              u2: ti.template(), i0, i1, out: ti.template()):
    """The velocity rows from h = V⁻¹(Lᵀτ + Gq): A δ + G q = V(δ + h); the rhs −V h − g (h of K L u*,
    g the known air pressure's force, = V(u* − u**)); over i0 ≤ i < i1 (every unknown face)."""
    for i in range(i0, i1):
        v = ti.cast(0.0, ti.f64)
        if minv[i] > 0.0:
            if ti.static(rhs):
                v = -(h[i] + u0[i] - u2[i]) / ti.cast(minv[i], ti.f64)
            else:
                v = (x[i] + h[i]) / ti.cast(minv[i], ti.f64)
        out[i] = v


@ti.kernel
def _primal(dim: ti.template(), rhs: ti.template(), x: ti.types.ndarray(), t: ti.types.ndarray(),
            u0: ti.types.ndarray(), u2: ti.types.ndarray(), minv: ti.types.ndarray(), vcm: ti.types.ndarray(),
            ve: ti.types.ndarray(), w: ti.types.ndarray(), pmask: ti.types.ndarray(), res: ivec3, resf: ivec3,
            slip: ti.f32, coef: ti.f64, target: ti.f64, oe: ti.i32, op: ti.i32, nu: ti.i32, h: ti.types.ndarray(),
            out: ti.types.ndarray(), slo: ivec3, cs: ivec3, es: ivec3, flo: ivec3, fs: ivec3, i0: ti.i32, i1: ti.i32,
            c0: ti.i32, c1: ti.i32):
    """out ← K x, the saddle point's operator (or, with `rhs`, its right-hand side from u0 = u*), as
    the passes J (its strain samples × k), the pressure rows, Jᵀ and the velocity rows in one launch (a MINRES iteration's launches
    cost ~0.5 ms of Python each on the CPU, as much as these loops); `out` is written on the spans
    [i0, i1) (faces) and nu + [c0, c1) (cells) only."""
    if ti.static(rhs):  # J u* for the right-hand side, else J x
        _j_body(dim, True, True, u0, t, vcm, ve, w, pmask, res, resf, slip, coef, target, oe, op, t, slo, cs, es)
    else:
        _j_body(dim, True, True, x, t, vcm, ve, w, pmask, res, resf, slip, coef, target, oe, op, t, slo, cs, es)
    _q_rows(rhs, t, x, pmask, op, nu, out, c0, c1)
    _jt_body(dim, t, minv, w, vcm, ve, pmask, res, resf, slip, oe, op, h, flo, fs)
    _primal_u(rhs, x, h, minv, u0, u2, i0, i1, out)


@ti.kernel
def _velocity_masses(dim: ti.template(), minv: ti.types.ndarray(), vf: ti.types.ndarray(), vdiag: ti.types.ndarray(),
                     w: ti.types.ndarray(), floor: ti.f32, resf: ivec3, mass: ti.types.ndarray(),
                     diag: ti.types.ndarray(), pminv: ti.types.ndarray()) -> ti.i32:
    """The preconditioner's face masses m̃ = max(V, floor·w), its diagonal m̃ + (the viscous solve's K
    diagonal) and 1/m̃; returns the number of unknown faces. A face of small mass V with its surface
    cell's pressure forms a pair [[V, w], [w, 0]] whose preconditioned eigenvalues stay O(1) for any
    split m̃·S̃ = w² of the pair's scale; with m̃ = V, MINRES's norm weighs the face's velocity error
    by V (10⁻³ at an air face), and left it 100 % of max|u| off on a honey rope."""
    count = 0
    for f in range(ncells(dim, resf)):
        I = unlin(dim, f, resf)
        for a in ti.static(range(dim)):
            i = f * dim + a
            m = 0.0
            d = 0.0
            pm = 0.0
            if minv[i] > 0.0:
                m = ti.max(1.0 / minv[i], floor * w[I][a])
                d = m + ti.max(vdiag[i] - vf[i], 0.0)
                pm = 1.0 / m
                count += 1
            mass[i] = m
            diag[i] = d
            pminv[i] = pm
    return count


@ti.kernel
def _schur_poisson(dim: ti.template(), minv: ti.types.ndarray(), w: ti.types.ndarray(), pmask: ti.types.ndarray(),
                   ctype: ti.types.ndarray(), res: ivec3, resf: ivec3, mtype: ti.types.ndarray(),
                   diag: ti.types.ndarray(), wlo: ti.types.ndarray()):
    """P = GᵀV⁻¹G on the pressure unknowns, as the finest level of the projection's multigrid."""
    for c in range(ncells(dim, res)):
        I = unlin(dim, c, res)
        t = AIR
        d = 0.0
        wl = ti.Vector([0.0] * dim)
        if pmask[c] == 1:
            t = LIQUID
            for a in ti.static(range(dim)):
                e = unit(dim, a)
                if _open(dim, w, I, a, res):
                    m = w[I][a] * w[I][a] * minv[_fidx(dim, I, a, resf)]
                    d += m
                    if I[a] >= 1:
                        if pmask[lin(dim, I - e, res)] == 1:
                            wl[a] = m
                if _open(dim, w, I + e, a, res):
                    d += w[I + e][a] * w[I + e][a] * minv[_fidx(dim, I + e, a, resf)]
        elif ctype[c] == SOLID:
            t = SOLID
        mtype[c] = t
        diag[c] = d
        wlo[c] = wl


@ti.kernel
def _schur_viscous(dim: ti.template(), minv: ti.types.ndarray(), adiag: ti.types.ndarray(), w: ti.types.ndarray(),
                   pmask: ti.types.ndarray(), res: ivec3, resf: ivec3, out: ti.types.ndarray()):
    """The viscous term of the Schur preconditioner per cell, 1/s − 1/d with s = Σ w²/A_ff and
    d = Σ w²/V_f over the cell's faces: ≈ 1.5–2·ν̂ in the interior (Cahouet–Chabard's 2ν̂), and ≈ 0
    at a surface cell whose air face has only the floor's mass, where that face, not viscosity,
    makes the Schur complement (2ν̂ there overstated S⁻¹ by ~10⁷: MINRES left the face's velocity
    7 % of max|u| off at a preconditioned residual of 10⁻⁶)."""
    for c in range(ncells(dim, res)):
        I = unlin(dim, c, res)
        v = 0.0
        if pmask[c] == 1:
            sa = 0.0
            sv = 0.0
            for a in ti.static(range(dim)):
                for side in ti.static(range(2)):
                    F = I + unit(dim, a) * side
                    if _open(dim, w, F, a, res):
                        fi = _fidx(dim, F, a, resf)
                        if minv[fi] > 0.0:
                            sa += w[F][a] * w[F][a] / adiag[fi]
                            sv += w[F][a] * w[F][a] * minv[fi]
            if sa > 0.0 and sv > 0.0:
                v = ti.max(1.0 / sa - 1.0 / sv, 0.0)
        out[c] = v


@ti.kernel
def _to_blocks(dim: ti.template(), r: ti.types.ndarray(), offs: ivec3, mtype: ti.types.ndarray(),
               mb: ti.types.ndarray(), pmask: ti.types.ndarray(), nu: ti.i32, pb: ti.types.ndarray(), f0: ti.i32,
               f1: ti.i32, c0: ti.i32, c1: ti.i32):
    """The preconditioner's right-hand sides: r's velocity part to the velocity V-cycles' levels
    (viscosity._to_mg), its q part to the pressure V-cycle's, on the faces f0 ≤ f < f1 and cells
    c0 ≤ c < c1 that hold the unknowns (the V-cycles read b only at their unknowns)."""
    visc._to_mg_body(dim, r, offs, mtype, mb, f0, f1)
    for c in range(c0, c1):
        pb[c] = ti.cast(r[nu + c], ti.f32) if pmask[c] == 1 else 0.0


@ti.kernel
def _from_blocks(dim: ti.template(), mx: ti.types.ndarray(), offs: ivec3, mtype: ti.types.ndarray(),
                 px: ti.types.ndarray(), extra: ti.types.ndarray(), pmask: ti.types.ndarray(), nu: ti.i32,
                 r: ti.types.ndarray(), z: ti.types.ndarray(), part: ti.types.ndarray(), f0: ti.i32, f1: ti.i32,
                 c0: ti.i32, c1: ti.i32) -> ti.f64:
    """z ← the V-cycles' results: the velocity part (viscosity._from_mg), the q part P⁻¹r + the viscous
    term·r (Cahouet–Chabard), on the unknowns' faces f0 ≤ f < f1 and cells c0 ≤ c < c1; return r·z."""
    ru = visc._from_mg_body(dim, mx, offs, mtype, r, z, part, f0, f1)
    nb = (c1 - c0 + BLOCK - 1) // BLOCK
    for blk in range(nb):
        acc = ti.cast(0.0, ti.f64)
        for c in range(c0 + blk * BLOCK, ti.min(c1, c0 + (blk + 1) * BLOCK)):
            zz = ti.cast(0.0, ti.f64)
            if pmask[c] == 1:
                zz = ti.cast(px[c], ti.f64) + ti.cast(extra[c], ti.f64) * r[nu + c]
            z[nu + c] = zz
            acc += r[nu + c] * zz
        part[blk] = acc
    return ru + block_total(part, nb)


@ti.kernel
def _guess(prev: ti.types.ndarray(), minv: ti.types.ndarray(), pmask: ti.types.ndarray(), scale: ti.f64, nu: ti.i32,
           nc: ti.i32, x0: ti.types.ndarray()):
    """The last solve's (δ, q) × the dt ratio on today's unknowns (0 elsewhere): a pour's viscous
    change and pressure per substep are nearly steady and ∝ dt (SPEC §11 warm start)."""
    for i in range(nu + nc):
        v = ti.cast(0.0, ti.f64)
        if i < nu:
            if minv[i] > 0.0:
                v = scale * prev[i]
        elif pmask[i - nu] == 1:
            v = scale * prev[i]
        x0[i] = v


@ti.kernel
def _neg_velocity(x: ti.types.ndarray(), nu: ti.i32, h: ti.types.ndarray()):
    for i in range(nu):
        h[i] = -x[i]


class StokesSolver:
    """One coupled solve per substep, on the viscous solver's weights and the projection's state."""

    def __init__(self, grid, viscosity, pressure):
        self.grid, self.visc, self.pressure, self.dim = grid, viscosity, pressure, grid.dim
        nc = grid.nc
        ncf = int(np.prod(viscosity.resf))
        self.ne = 1 if self.dim == 2 else 3
        self.oe = nc * self.dim
        self.op = self.oe + ncf * self.ne
        self.n = self.op + nc                             # the dual's unknowns y = (τ, q)
        self.nu = ncf * self.dim                          # the primal's velocity unknowns (then q)
        self.minv = ti.ndarray(ti.f32, self.nu)           # 1/V_f on the unknown faces, else 0
        self.pmask = ti.ndarray(ti.i32, nc)               # 1: the cell's pressure is unknown
        self.h = ti.ndarray(ti.f64, self.nu)              # V⁻¹Jᵀy
        self.method = viscosity.params.stokes_solver
        if self.method == "cg":
            self.diag = ti.ndarray(ti.f32, self.n)
            self.cg = PCG(self.n, parallel=True)
        else:
            self.t = ti.ndarray(ti.f64, self.n)           # J u, then (K L u, q)
            self.mass = ti.ndarray(ti.f32, self.nu)       # A's face masses and diagonal, for the V-cycles
            self.adiag = ti.ndarray(ti.f32, self.nu)
            self.pminv = ti.ndarray(ti.f32, self.nu)
            self.ustar0 = ti.ndarray(ti.f64, self.nu)     # u* (v.ustar becomes u**)
            self.sextra = ti.ndarray(ti.f32, nc)          # the Schur preconditioner's viscous term per cell
            self.mr = MINRES(self.nu + nc)
            self._prev = ti.ndarray(ti.f64, self.nu + nc)  # the last solve's (δ, q), for the warm start
            self._x0 = ti.ndarray(ti.f64, self.nu + nc)
            self._prev_dt = 0.0
        self.floor = pressure.params.theta_min  # the smallest mass of a face with liquid (× its open fraction)
        self.floor_air = FLOOR_AIR
        self.last = dict(iters=0, residual=0.0, converged=True)

    def solve(self, dt: float, density: float, target: float = 0.0) -> dict:
        """grid.u ← the velocity of the coupled step (u* in grid.u, gravity added, tension's κ and
        jump already in the projection's arrays); `target`: the volume controller's divergence (1/s)."""
        g, v, pr, dim = self.grid, self.visc, self.pressure, self.dim
        vp = v.params
        lap = vp.method == "laplacian"
        if lap:
            raise ValueError("viscosity.coupling=stokes needs viscosity.method=variational")
        slip = v._slip()
        coef = dt / (density * g.dx * g.dx)
        visc._fractions(dim, g.rho, g.solid_cell, g.res3, v.vol)
        visc._weights(dim, False, v.vol, g.rho, g.solid_cell, v.mu, g.w, g.res3, v.resf, slip, int(v.params.film_drag),
                      coef, visc.MIN_DIAG, v.vcm, v.ve, v.vf, v.diag)
        if v.n_held:
            visc._hold(dim, g.u, v.hold_mask, v.hold_val, v.resf, v.diag)
        umax = float(visc._gather(dim, g.u, v.diag, v.resf, v.ustar))
        if self.method == "minres":
            self.ustar0.copy_from(v.ustar)  # u*, before _faces makes it u**
        _faces(dim, g.ctype, g.rho, pr.kappa, pr.jump, g.w, v.vf, v.diag, v.hold_mask, self.floor, self.floor_air,
               g.res3, v.resf, self.minv, self.pmask, v.ustar)
        tol = min(vp.tol, pr.params.tol * 10.0) * max(umax, pr.jump_scale, 1e-6)
        if self.method == "cg":
            iters, res, ok, y, op = self._solve_dual(slip, coef, target, tol)
        else:
            iters, res, ok, y, op = self._solve_primal(dt, slip, coef, target, tol)
        if not math.isfinite(res):
            from .errors import SimulationError
            raise SimulationError("Stokes solve diverged (residual is not finite). Hint: check "
                                  "material.viscosity and the scene's velocities")
        _update(dim, v.ustar if self.method == "cg" else self.ustar0, self.h, self.minv, self.pmask, g.w, g.res3,
                v.resf, g.u, g.valid)
        _pressure_out(dim, y, self.pmask, op, g.res3, pr.q, pr.mtype, g.ctype)
        pr._levels_current = False  # the projection's hierarchy arrays now hold this solve's
        self.last = dict(iters=iters, residual=res, converged=ok)
        v.last = self.last  # the stats' visc_* and cg_* both report the one coupled solve
        pr.last.update(iters=iters, residual=res, target=target)
        return self.last

    def _solve_dual(self, slip, coef, target, tol):
        """Jacobi-preconditioned CG on (J V⁻¹ Jᵀ + diag(k⁻¹, 0)) y = J u** + (0; cΔx); h ← V⁻¹Jᵀy."""
        g, v, dim = self.grid, self.visc, self.dim
        _diag(dim, self.minv, v.vcm, v.ve, g.w, self.pmask, g.res3, v.resf, slip, coef, self.oe, self.op, self.diag)
        full = (0, 0, 0)
        cs, es, fs = tuple(g.res3), tuple(v.resf), tuple(v.resf)
        cg = self.cg
        _j(dim, True, v.ustar, cg.b, v.vcm, v.ve, g.w, self.pmask, g.res3, v.resf, slip, coef, target * g.dx,
           self.oe, self.op, cg.b, full, cs, es)

        def apply(s, As):
            _jt(dim, s, self.minv, g.w, v.vcm, v.ve, self.pmask, g.res3, v.resf, slip, self.oe, self.op, self.h,
                full, fs)
            _j(dim, False, self.h, s, v.vcm, v.ve, g.w, self.pmask, g.res3, v.resf, slip, coef, 0.0, self.oe,
               self.op, As, full, cs, es)
            return float(_dot(s, As, self.n, cg.part))

        def precond(r, r32, z):
            return jacobi(True, r, self.diag, z, self.n, cg.part)

        iters, res = cg.solve(apply, precond, tol, v.params.max_iters)
        _jt(dim, cg.q, self.minv, g.w, v.vcm, v.ve, self.pmask, g.res3, v.resf, slip, self.oe, self.op, self.h,
            full, fs)
        return iters, res, res <= tol, cg.q, self.op

    def _solve_primal(self, dt, slip, coef, target, tol):
        """MINRES on the saddle point (see `_q_rows`'s block comment); h ← −δ (u = u* + δ)."""
        g, v, pr, dim, nu = self.grid, self.visc, self.pressure, self.dim, self.nu
        mr, t = self.mr, self.t
        # the loops visit only the unknown faces' box (a rope fills ~1/3 of the honey grid's) and the
        # samples that read them, the box grown by one, as the viscous solve's (viscosity.py)
        flo, _, fs, slo, cs, es = v._loop_boxes(g.res3, self.minv)
        t.fill(0.0)

        spans = self._spans(flo, fs, slo, cs)
        (i0, i1), (p0, p1) = spans
        fc = (i0 // dim, (i1 + dim - 1) // dim, p0 - nu, p1 - nu)  # the same spans as faces and cells

        def operator(x, out, rhs=False):  # the right-hand side everywhere (MINRES's b must be 0 off the spans)
            lim = (0, nu, 0, g.nc) if rhs else (i0, i1, p0 - nu, p1 - nu)
            _primal(dim, rhs, x, t, self.ustar0, v.ustar, self.minv, v.vcm, v.ve, g.w, self.pmask, g.res3, v.resf,
                    slip, coef, target * g.dx if rhs else 0.0, self.oe, self.op, nu, self.h, out, slo, cs, es, flo,
                    fs, *lim)

        operator(mr.x, mr.b, rhs=True)
        # the preconditioner's hierarchies: velocity (viscosity.py's, on A's masses), pressure (the projection's)
        nf = int(_velocity_masses(dim, self.minv, v.vf, v.diag, g.w, PREC_MASS_FLOOR, v.resf, self.mass, self.adiag,
                                  self.pminv))
        _mg_fine(dim, False, v.mg_offs, g.res3, v.resf, v.vcm, v.ve, self.mass, self.adiag, coef, v.mg_mtype,
                 v.mg_diag, v.mg_wlo, v.mg_mass, v.mg_extra)
        for lv in v.mg_levels:
            for (of, rf), (oc, rc) in zip(lv[:-1], lv[1:]):
                _mg_coarsen(dim, of, rf, oc, rc, v.mg_mtype, v.mg_diag, v.mg_wlo, v.mg_mass, v.mg_extra)
        v.mg_rows.build(v.mg_mtype, v.mg_x, v.mg_r)
        _schur_poisson(dim, self.pminv, g.w, self.pmask, g.ctype, g.res3, v.resf, pr.mtype, pr.diag, pr.wlo)
        pr._build_levels()
        _schur_viscous(dim, self.pminv, self.adiag, g.w, self.pmask, g.res3, v.resf, self.sextra)
        varrays = (v.mg_mtype, v.mg_diag, v.mg_wlo, v.mg_x, v.mg_b, v.mg_r)
        nc = g.nc

        def precond(r, z):  # the velocity and pressure V-cycles side by side, their coarse levels in one launch
            _to_blocks(dim, r, v.mg_offs, v.mg_mtype, v.mg_b, self.pmask, nu, pr.mb, *fc)
            vcycle(dim, varrays, visc.MG_PARALLEL_CELLS, visc.MG_SMOOTH, visc.MG_OMEGA, visc.MG_COARSE_SWEEPS, v.mg_rows,
                   gs=True, flat=v.atomic, also=pr.cycle())
            return float(_from_blocks(dim, v.mg_x, v.mg_offs, v.mg_mtype, pr.mx, self.sextra, self.pmask, nu, r, z,
                                      mr.part, *fc))

        # √(rᵀM⁻¹r) is about the error's energy norm, √(Σ V_f e_f² + ...): stop at an RMS velocity error
        # of tol·max|u| over the unknown faces
        atol = tol * RMS_TOL * math.sqrt(max(nf, 1))
        x0 = None
        if v.params.warm_start and self._prev_dt > 0.0:
            _guess(self._prev, self.minv, self.pmask, dt / self._prev_dt, nu, nc, self._x0)
            x0 = self._x0
        iters, _ = mr.solve(operator, precond, 0.0, v.params.max_iters, x0=x0, atol=atol, spans=spans)
        if v.params.warm_start:
            self._prev.copy_from(mr.x)
            self._prev_dt = dt
        res = mr.norm / math.sqrt(max(nf, 1))
        _neg_velocity(mr.x, nu, self.h)
        return iters, res, mr.norm <= atol, mr.x, nu

    def _spans(self, flo, fs, slo, cs) -> tuple:
        """MINRES's index spans of the unknowns: the velocities' (faces f·dim + a, f in the unknown faces'
        box) and the pressures' (nu + c, c in the cells beside those faces: _faces gives a cell a
        pressure unknown only where one of its faces is an unknown); the flat order runs z slowest."""
        dim, nu = self.dim, self.nu
        if any(int(fs[a]) <= 0 for a in range(dim)):
            return (0, 0), (nu, nu)

        def lin(I, res):
            return int(I[0]) + int(res[0]) * (int(I[1]) + int(res[1]) * int(I[2]))

        rf, rc = self.visc.resf, self.grid.res3
        fhi = [int(flo[a]) + int(fs[a]) - 1 for a in range(3)]
        chi = [int(slo[a]) + max(int(cs[a]), 1) - 1 for a in range(3)]
        return ((dim * lin(flo, rf), dim * (lin(fhi, rf) + 1)),
                (nu + lin(slo, rc), nu + lin(chi, rc) + 1))


def beside_the_dual(sim, rows: list) -> None:
    """From now on `sim`'s coupled solve first runs CG on the stress–pressure dual (the reference) from
    the same u*, then its own MINRES, whose result the run keeps; each substep appends to `rows` the
    wall times, iterations, whether CG converged and the largest velocity difference on the faces G2P
    reads (relative to max|u*|). For `bench stokes` and the tests."""
    import dataclasses
    import time
    v = sim.viscosity
    base = v.params
    v.params = dataclasses.replace(base, stokes_solver="cg")
    ref = StokesSolver(sim.grid, v, sim.pressure)
    v.params = base
    mine = sim.stokes.solve

    def both(dt, density, target=0.0):
        g = sim.grid
        u0 = g.u.to_numpy()
        ti.sync()
        t0 = time.perf_counter()
        a = ref.solve(dt, density, target)
        ti.sync()
        t1 = time.perf_counter()
        ua = g.u.to_numpy()
        g.u.from_numpy(u0)
        ti.sync()
        t2 = time.perf_counter()
        b = mine(dt, density, target)
        ti.sync()
        t3 = time.perf_counter()
        valid = g.valid.to_numpy() > 0
        d = np.abs((ua - g.u.to_numpy()) * valid)
        umax = max(float(np.abs(u0).max()), 1e-12)
        rows.append(dict(cg_s=t1 - t0, cg_iters=a["iters"], cg_converged=bool(a["converged"]), minres_s=t3 - t2,
                         minres_iters=b["iters"], max_diff=float(d.max() / umax),
                         faces_over_1pct=int((d > 0.01 * umax).sum()), faces=int(valid.sum())))
        return b

    sim.stokes.solve = both
