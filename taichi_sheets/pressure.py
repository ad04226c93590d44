"""Pressure projection (SPEC §1.9): ghost-fluid free surface, fractional solid faces (Batty et al.
2007), preconditioned CG with a multigrid V-cycle preconditioner, and PI control of the volume.

Unknown: q = p·dt/(ρ·Δx) (m/s) per liquid cell. The system A q = b has, per liquid cell i,
  (A q)_i = Σ_liquid nb w_f (q_i − q_j) + Σ_air nb (w_f/θ_f) q_i,   b_i = −Σ_f ±w_f u*_f + Δx·c,
so the residual is r = −Δx·div(u_new): stopping at max|r| ≤ tol·max|u| bounds the divergence the way
the acceptance test measures it. θ_f = φ_i/(φ_i − φ_j) from the density level set φ = ½ − ρ (the
liquid's edge reads ρ = ½), clamped below by θ_min (Gibou et al. 2002; Enright et al. 2003).

The preconditioner follows McAdams et al. 2010: a coarse cell is air if any child is, else liquid if
any child is, else solid; trilinear prolongation and its scaled transpose; red-black Gauss–Seidel
smoothing (red-black before, black-red after; damped Jacobi as McAdams on request), so the V-cycle is
a fixed symmetric operator, as CG requires. All levels live in one flat array (per-level offsets), so
kernels compile once, not per level; the V-cycle visits only the rows that hold liquid.
"""

import math

import numpy as np
import taichi as ti

from .funcs import block_total, face_exists, inside, ivec3, lin, ncells, unit, unlin
from .grid import AIR, LIQUID, SOLID
from .linsolve import PCG
from .linsolve import serial
from .linsolve.multigrid import ActiveRows, vcycle
from .linsolve.serial import apply_row, precond_row, stencil64

BLOCK = 1024
PARALLEL_CELLS = 60_000  # below this a level's loops run serially (CPU)


@ti.func
def _theta(phi_l, phi_a, theta_min, theta_thin):
    """Ghost-fluid fraction of the face's span on the liquid side (φ = ½ − ρ). A liquid cell (Eq. 15
    counts a cell ≥ α_L = 0.2 full) that reads ρ ≤ ½ has its surface at or before its own centre:
    `theta_thin` (θ_min with the leapfrog advection; 1, the air cell's centre, with the trapezoid,
    whose energy gain the surface a cell too far out happens to offset: see `advection`)."""
    t = 1.0  # the air cell reads ρ ≥ ½ too: the surface at its centre (first order)
    if phi_l < 0.0 and phi_a > 0.0:
        t = ti.max(phi_l / (phi_l - phi_a), theta_min)
    elif phi_l >= 0.0:
        t = theta_thin
    return t


@ti.func
def _kappa_gamma(rho_a, rho_b, k_a, k_b):
    """Curvature at the interface between two cells: that of the cell nearer the level ρ = ½ (κ from
    the B-spline density is good within half a cell of the surface; a cell deeper than a cell has
    a flat neighbour whose normal is undefined)."""
    return k_a if ti.abs(rho_a - 0.5) <= ti.abs(rho_b - 0.5) else k_b


@ti.func
def _open(dim: ti.template(), ctype: ti.template(), I, a: ti.template(), res):
    """Face on the lower a-side of cell I joins two non-solid cells."""
    ok = I[a] >= 1 and I[a] <= res[a] - 1
    if ok:
        ok = ctype[lin(dim, I, res)] != SOLID and ctype[lin(dim, I - unit(dim, a), res)] != SOLID
    return ok


@ti.kernel
def _assemble(dim: ti.template(), ctype: ti.types.ndarray(), rho: ti.types.ndarray(), w: ti.types.ndarray(),
              u: ti.types.ndarray(), res: ivec3, theta_min: ti.f32, theta_thin: ti.f32, target: ti.f32,
              kappa: ti.types.ndarray(), jump: ti.f32, mtype: ti.types.ndarray(), diag: ti.types.ndarray(),
              wlo: ti.types.ndarray(), b: ti.types.ndarray()) -> ti.f32:
    """A and b on the finest level; returns max|u*| on the faces that touch liquid (a return, not an
    array to read back: a read-back is one more launch)."""
    umax = 0.0
    for c in range(ncells(dim, res)):
        I = unlin(dim, c, res)
        t = ctype[c]
        d = 0.0
        wl = ti.Vector([0.0] * dim)
        bb = ti.cast(0.0, ti.f64)
        if t == LIQUID:
            phi_i = 0.5 - rho[c]
            for a in ti.static(range(dim)):
                e = unit(dim, a)
                for side in ti.static(range(2)):
                    F = I + e * side          # the face's index
                    J = I - e + 2 * e * side  # the neighbour
                    if inside(dim, J, res) and w[F][a] > 0.0:
                        tj = ctype[lin(dim, J, res)]
                        if tj == LIQUID:
                            d += w[F][a]
                            if ti.static(side == 0):
                                wl[a] = w[F][a]
                        elif tj == AIR:
                            j = lin(dim, J, res)
                            th = _theta(phi_i, 0.5 - rho[j], theta_min, theta_thin)
                            d += w[F][a] / th
                            # surface tension: the liquid's pressure at the interface is σκ_Γ
                            # (Kang, Fedkiw & Liu 2000), a known value moved to the right-hand side
                            bb += ti.cast(w[F][a] / th * jump * _kappa_gamma(rho[c], rho[j], kappa[c], kappa[j]), ti.f64)
                    if _open(dim, ctype, F, a, res):
                        flux = w[F][a] * u[F][a]
                        bb += ti.cast(flux if side == 0 else -flux, ti.f64)
                        ti.atomic_max(umax, ti.abs(u[F][a]))
            bb += ti.cast(target, ti.f64)
        m = t
        if t == LIQUID and d <= 0.0:
            m = SOLID  # sealed by solids on every side: no unknown
        mtype[c] = m
        diag[c] = d if m == LIQUID else 0.0
        wlo[c] = wl
        b[c] = bb if m == LIQUID else 0.0
    return umax


@ti.kernel
def _update(dim: ti.template(), mtype: ti.types.ndarray(), ctype: ti.types.ndarray(), rho: ti.types.ndarray(),
            w: ti.types.ndarray(), q: ti.types.ndarray(), u: ti.types.ndarray(), valid: ti.types.ndarray(),
            res: ivec3, theta_min: ti.f32, theta_thin: ti.f32, kappa: ti.types.ndarray(), jump: ti.f32):
    """u ← u − ∇q on faces touching liquid (ghost values q_air = q_liq + (q_Γ − q_liq)/θ with the
    interface value q_Γ = jump·κ_Γ, 0 without surface tension), solid faces take the solid's velocity
    (0), faces between air cells become invalid until extrapolated."""
    for I in ti.grouped(u):
        for a in ti.static(range(dim)):
            if face_exists(dim, I, a, res):
                if not _open(dim, ctype, I, a, res) or w[I][a] <= 0.0:
                    u[I][a] = 0.0
                    valid[I][a] = 1
                else:
                    cl = lin(dim, I - unit(dim, a), res)
                    cr = lin(dim, I, res)
                    tl, tr = mtype[cl], mtype[cr]
                    if tl == LIQUID and tr == LIQUID:
                        u[I][a] -= ti.cast(q[cr] - q[cl], ti.f32)
                        valid[I][a] = 1
                    elif tl == LIQUID:
                        th = _theta(0.5 - rho[cl], 0.5 - rho[cr], theta_min, theta_thin)
                        qg = jump * _kappa_gamma(rho[cl], rho[cr], kappa[cl], kappa[cr])
                        u[I][a] += (ti.cast(q[cl], ti.f32) - qg) / th
                        valid[I][a] = 1
                    elif tr == LIQUID:
                        th = _theta(0.5 - rho[cr], 0.5 - rho[cl], theta_min, theta_thin)
                        qg = jump * _kappa_gamma(rho[cr], rho[cl], kappa[cr], kappa[cl])
                        u[I][a] += (qg - ti.cast(q[cr], ti.f32)) / th
                        valid[I][a] = 1
                    else:
                        valid[I][a] = 0


@ti.kernel
def _density_rhs(mtype: ti.types.ndarray(), rho: ti.types.ndarray(), b: ti.types.ndarray(), nc: ti.i32,
                 scale: ti.f32, band: ti.f32) -> ti.f64:
    """b ← scale·max(ρ − 1 − band, 0) on liquid cells (the over-density to move away); return max|b|."""
    out = ti.cast(0.0, ti.f64)
    for c in range(nc):
        v = ti.cast(0.0, ti.f64)
        if mtype[c] == LIQUID:
            v = ti.cast(scale * ti.max(rho[c] - 1.0 - band, 0.0), ti.f64)
        b[c] = v
        ti.atomic_max(out, v)
    return out


@ti.func
def _dface(dim: ti.template(), mtype: ti.template(), ctype: ti.template(), rho: ti.template(), w: ti.template(),
           q: ti.template(), I, a: ti.template(), res, theta_min, theta_thin):
    """−∂q/∂x_a on the open face I (ghost fluid at the free surface as in `_update`), 0 elsewhere."""
    val = 0.0
    if _open(dim, ctype, I, a, res) and w[I][a] > 0.0:
        cl = lin(dim, I - unit(dim, a), res)
        cr = lin(dim, I, res)
        tl, tr = mtype[cl], mtype[cr]
        if tl == LIQUID and tr == LIQUID:
            val = -ti.cast(q[cr] - q[cl], ti.f32)
        elif tl == LIQUID:
            val = ti.cast(q[cl], ti.f32) / _theta(0.5 - rho[cl], 0.5 - rho[cr], theta_min, theta_thin)
        elif tr == LIQUID:
            val = -ti.cast(q[cr], ti.f32) / _theta(0.5 - rho[cr], 0.5 - rho[cl], theta_min, theta_thin)
    return val


@ti.kernel
def _displacement(dim: ti.template(), mtype: ti.types.ndarray(), ctype: ti.types.ndarray(), rho: ti.types.ndarray(),
                  w: ti.types.ndarray(), q: ti.types.ndarray(), d: ti.types.ndarray(), res: ivec3, theta_min: ti.f32,
                  theta_thin: ti.f32, cap: ti.f32):
    """d ← −∇q on open faces touching liquid; each component clamped to ±cap. A closed face (a wall)
    takes the next face's value where that points away from the wall: interpolated between 0 at
    the wall and the next face, d would leave the particles pressed against a wall in place
    (advection clamps overshooting particles there: at CFL 3 a dam break's floor row reached ρ ≈ 3)."""
    for I in ti.grouped(d):
        for a in ti.static(range(dim)):
            val = 0.0
            if face_exists(dim, I, a, res):
                if _open(dim, ctype, I, a, res) and w[I][a] > 0.0:
                    val = _dface(dim, mtype, ctype, rho, w, q, I, a, res, theta_min, theta_thin)
                else:
                    e = unit(dim, a)
                    if I[a] < res[a] and mtype[lin(dim, I, res)] == LIQUID:          # liquid above the wall
                        val = ti.max(_dface(dim, mtype, ctype, rho, w, q, I + e, a, res, theta_min, theta_thin), 0.0)
                    elif I[a] >= 1 and mtype[lin(dim, I - e, res)] == LIQUID:        # liquid below it
                        val = ti.min(_dface(dim, mtype, ctype, rho, w, q, I - e, a, res, theta_min, theta_thin), 0.0)
            d[I][a] = ti.min(ti.max(val, -cap), cap)


@ti.kernel
def _max_divergence(dim: ti.template(), mtype: ti.types.ndarray(), ctype: ti.types.ndarray(),
                    w: ti.types.ndarray(), u: ti.types.ndarray(), res: ivec3) -> ti.f64:
    """max over liquid cells of |Σ_f ±w_f u_f| (= Δx·|div u|), closed faces counted as 0."""
    out = ti.cast(0.0, ti.f64)
    for c in range(ncells(dim, res)):
        if mtype[c] == LIQUID:
            I = unlin(dim, c, res)
            s = ti.cast(0.0, ti.f64)
            for a in ti.static(range(dim)):
                e = unit(dim, a)
                if _open(dim, ctype, I + e, a, res):
                    s += ti.cast(w[I + e][a] * u[I + e][a], ti.f64)
                if _open(dim, ctype, I, a, res):
                    s -= ti.cast(w[I][a] * u[I][a], ti.f64)
            ti.atomic_max(out, ti.abs(s))
    return out


@ti.kernel
def _volume(dim: ti.template(), rho: ti.types.ndarray(), solid: ti.types.ndarray(), nc: ti.i32,
            part: ti.types.ndarray()) -> ti.f64:
    """Σ min(ρ_c, 1) over open cells: the liquid's volume in cells (blocked sum: deterministic)."""
    nb = (nc + BLOCK - 1) // BLOCK
    for blk in range(nb):
        s = ti.cast(0.0, ti.f64)
        for c in range(blk * BLOCK, ti.min(nc, (blk + 1) * BLOCK)):
            if solid[c] == 0:
                s += ti.cast(ti.min(rho[c], 1.0), ti.f64)
        part[blk] = s
    return block_total(part, nb)


@ti.kernel
def _mg_coarsen(dim: ti.template(), offf: ti.i32, resf: ivec3, offc: ti.i32, resc: ivec3,
                mtype: ti.types.ndarray(), diag: ti.types.ndarray(), wlo: ti.types.ndarray()):
    for c in range(ncells(dim, resc)):
        J = unlin(dim, c, resc)
        any_air = False
        any_liq = False
        for o in ti.static(ti.grouped(ti.ndrange(*([2] * dim)))):
            I = 2 * J + o
            if inside(dim, I, resf):
                t = mtype[offf + lin(dim, I, resf)]
                if t == AIR:
                    any_air = True
                elif t == LIQUID:
                    any_liq = True
        mtype[offc + c] = AIR if any_air else (LIQUID if any_liq else SOLID)
    for c in range(ncells(dim, resc)):
        J = unlin(dim, c, resc)
        d = 0.0
        wl = ti.Vector([0.0] * dim)
        if mtype[offc + c] == LIQUID:
            for a in ti.static(range(dim)):
                e = unit(dim, a)
                for side in ti.static(range(2)):
                    K = J - e + 2 * e * side
                    if inside(dim, K, resc):
                        tk = mtype[offc + lin(dim, K, resc)]
                        if tk != SOLID:
                            d += 1.0
                            if ti.static(side == 0):
                                if tk == LIQUID:
                                    wl[a] = 1.0
        diag[offc + c] = d
        wlo[offc + c] = wl


# --- the multigrid preconditioner and the operator as callbacks of linsolve.PCG -----------------
@ti.kernel
def _precond_dot(par: ti.template(), mx: ti.types.ndarray(), z: ti.types.ndarray(), r: ti.types.ndarray(), nc: ti.i32,
                 part: ti.types.ndarray()) -> ti.f64:
    """z ← M⁻¹r (from the V-cycle's result) and return r·z."""
    nb = (nc + BLOCK - 1) // BLOCK
    ti.loop_config(serialize=not par)
    for blk in range(nb):
        s = ti.cast(0.0, ti.f64)
        for c in range(blk * BLOCK, ti.min(nc, (blk + 1) * BLOCK)):
            z[c] = ti.cast(mx[c], ti.f64)
            s += r[c] * z[c]
        part[blk] = s
    return block_total(part, nb)


@ti.kernel
def _apply_dot(dim: ti.template(), par: ti.template(), res: ivec3, mtype: ti.types.ndarray(), diag: ti.types.ndarray(),
               wlo: ti.types.ndarray(), s: ti.types.ndarray(), As: ti.types.ndarray(), nc: ti.i32,
               part: ti.types.ndarray()) -> ti.f64:
    """As ← A s and return s·As."""
    nb = (nc + BLOCK - 1) // BLOCK
    ti.loop_config(serialize=not par)
    for blk in range(nb):
        acc = ti.cast(0.0, ti.f64)
        for c in range(blk * BLOCK, ti.min(nc, (blk + 1) * BLOCK)):
            y = ti.cast(0.0, ti.f64)
            if mtype[c] == LIQUID:
                y = stencil64(dim, res, diag, wlo, s, c, unlin(dim, c, res))
            As[c] = y
            acc += s[c] * y
        part[blk] = acc
    return block_total(part, nb)


@ti.kernel
def _precond_dot_rows(dim: ti.template(), par: ti.template(), res: ivec3, mx: ti.types.ndarray(),
                      z: ti.types.ndarray(), r: ti.types.ndarray(), rows: ti.types.ndarray(), nrow: ti.i32,
                      part: ti.types.ndarray()) -> ti.f64:
    """`_precond_dot` on the listed x-rows (partial sums per row, then in row order: deterministic)."""
    ti.loop_config(serialize=not par)
    for k in range(nrow):
        part[k] = precond_row(res, mx, z, r, rows[k])
    return block_total(part, nrow)


@ti.kernel
def _apply_dot_rows(dim: ti.template(), par: ti.template(), res: ivec3, mtype: ti.types.ndarray(),
                    diag: ti.types.ndarray(), wlo: ti.types.ndarray(), s: ti.types.ndarray(), As: ti.types.ndarray(),
                    rows: ti.types.ndarray(), nrow: ti.i32, part: ti.types.ndarray()) -> ti.f64:
    """`_apply_dot` on the listed x-rows, the cell coordinates from the row (no divisions)."""
    ti.loop_config(serialize=not par)
    for k in range(nrow):
        part[k] = apply_row(dim, res, mtype, diag, wlo, s, As, rows[k])
    return block_total(part, nrow)


class PressureSolver:
    def __init__(self, grid, params, atomic_backend: bool = False):
        self.grid, self.params = grid, params
        self.atomic_backend = atomic_backend
        self.one_launch = True  # small grids: the whole CG in one kernel (linsolve/serial.py); False: PCG's loop
        self.theta_thin = 1.0  # θ of a liquid cell reading ρ ≤ ½ (`_theta`); the solver sets it per `advection`
        self.dim = grid.dim
        nc = grid.nc
        self.levels = []  # (offset, res3)
        res, off = list(grid.res), 0
        max_levels = 12 if params.multigrid else 1
        while True:
            self.levels.append((off, tuple(res) + (1,) * (3 - self.dim)))
            off += int(np.prod(res))
            if len(self.levels) >= max_levels or min(res) <= 4:
                break
            res = [(r + 1) // 2 for r in res]
        total = off
        self.mtype = ti.ndarray(ti.i32, total)   # per level: SOLID / LIQUID / AIR
        self.diag = ti.ndarray(ti.f32, total)    # A's diagonal per level
        self.wlo = ti.Vector.ndarray(self.dim, ti.f32, total)  # coupling to the lower neighbour per axis
        self.mx = ti.ndarray(ti.f32, total)      # V-cycle solution / correction
        self.mb = ti.ndarray(ti.f32, total)      # V-cycle right-hand side
        self.mr = ti.ndarray(ti.f32, total)      # V-cycle residual
        self.rows = ActiveRows(self.levels)      # per level, the rows the V-cycle visits
        # CG on the finest level; its f32 residual copy is the V-cycle's input (mb's level 0)
        self.cg = PCG(nc, r32=self.mb, parallel=self._par(0))
        self.q = self.cg.q                       # pressure unknown q = p·dt/(ρΔx), m/s
        self.b = self.cg.b
        self.part = ti.ndarray(ti.f64, total // BLOCK + 2)
        self.kappa = ti.ndarray(ti.f32, nc)      # interface curvature at cell centres (1/m), surface tension
        self.kappa.fill(0.0)
        self.jump = 0.0                          # σ·dt/(ρΔx): q_Γ = jump·κ (0: no surface tension)
        self.jump_scale = 0.0                    # max |q_Γ| (m/s): sets the CG tolerance's scale too
        # PI volume controller state (SPEC §1.9)
        self.V0: float | None = None
        self.y = 0.0
        self.last = dict(iters=0, residual=0.0, volume=0.0)
        self._q_keep = None                      # q saved across the density correction's solve
        self._levels_current = False             # the coarse levels hold the assembled A
        self.part_rows = ti.ndarray(ti.f64, int(np.prod(grid.res[1:])) + 1)  # per-row partial sums

    # -- volume ----------------------------------------------------------------------------------
    def volume(self) -> float:
        g = self.grid
        return _volume(self.dim, g.rho, g.solid_cell, g.nc, self.part) * g.dx ** self.dim

    def _volume_target(self, dt: float) -> float:
        """Divergence target c (1/s) of the PI controller: x = (V − V0)/V0, y += x·dt,
        kp = 2.3/(25·dt), ki = kp²/16, c = −(kp·x + ki·y)/(x + 1); guarded three ways, since a
        controller that cannot act winds up and blows the run up (issue 13):
        - a liquid that touches no air (a full closed tank) cannot change its volume: the
          projection's Neumann problem has a solution only for a zero-mean target, so c = 0;
        - |x| below `volume_deadband` is not integrated (round-off of a tank at rest);
        - |c| is capped where the surface would move by more than `volume_max_shift` cells per
          substep (few surface cells, as in a nearly full tank), and y does not integrate while it is."""
        prm = self.params
        V = self.volume()
        self.last["volume"] = V
        self.last["volume_control"] = "off"
        if not prm.volume_correction or not self.V0:
            return 0.0
        sealed, n_liquid, n_surface = self.topology()
        if sealed:
            self.last["volume_control"] = "sealed"
            return 0.0
        x = (V - self.V0) / self.V0
        if abs(x) < prm.volume_deadband:
            x = 0.0
        y = self.y + x * dt
        kp = 2.3 / (25.0 * dt)
        ki = kp * kp / 16.0
        c = -(kp * x + ki * y) / (x + 1.0)
        # c·dt·N_liquid cells of volume pass through N_surface cells: the surface moves by that over their
        # count (cells); a nearly full tank has a handful, and all of the correction jets through them
        cmax = prm.volume_max_shift * n_surface / max(n_liquid, 1) / dt
        if abs(c) > cmax:
            self.last["volume_control"] = "saturated"
            return math.copysign(cmax, c)
        self.y = y
        self.last["volume_control"] = "on"
        return c

    def topology(self) -> tuple[bool, int, int]:
        """(sealed, liquid cells, surface cells): sealed when some face-connected body of liquid
        cells borders no air cell (it fills a closed container), so no divergence target can act on
        it; surface cells are liquid cells with an air face neighbour."""
        from scipy import ndimage
        ct = self.grid.ctype.to_numpy().reshape(tuple(reversed(self.grid.res)))  # x fastest
        liquid, air = ct == LIQUID, ct == AIR
        n_liquid = int(np.count_nonzero(liquid))
        if n_liquid == 0 or not air.any():
            return n_liquid > 0, n_liquid, 0
        surface = ndimage.binary_dilation(air) & liquid
        labels, n = ndimage.label(liquid)
        wet = np.unique(labels[surface])
        return bool(np.count_nonzero(wet) < n), n_liquid, int(np.count_nonzero(surface))

    # -- projection ------------------------------------------------------------------------------
    def assemble(self, dt: float, target: float = 0.0, jump: float | None = None) -> float:
        """Build A and b on the finest level from the cell types and u*; return max|u*| on faces
        touching liquid. `jump`: the tension jump's coefficient (default self.jump)."""
        g = self.grid
        self._levels_current = False
        return float(_assemble(self.dim, g.ctype, g.rho, g.w, g.u, g.res3, self.params.theta_min, self.theta_thin,
                               target * g.dx, self.kappa, self.jump if jump is None else jump, self.mtype, self.diag,
                               self.wlo, self.b))

    def project(self, dt: float, control: bool = True, tension: bool = True) -> dict:
        """Make u divergence-free in the liquid; `control=False`: without the volume controller's
        target, `tension=False`: without the tension jump (both act once per substep: when a
        viscous step splits the projection in two, its first half takes the jump, so that viscosity
        damps the capillary impulse, and its second the controller)."""
        g = self.grid
        c = self._volume_target(dt) if control else 0.0
        jump = self.jump if tension else 0.0
        umax = self.assemble(dt, c, jump)
        tol = self.params.tol * max(umax, self.jump_scale if tension else 0.0, 1e-6)
        iters, res = self.solve(tol)
        _update(self.dim, self.mtype, g.ctype, g.rho, g.w, self.q, g.u, g.valid, g.res3, self.params.theta_min,
                self.theta_thin, self.kappa, jump)
        self.last.update(iters=iters, residual=res, target=c)
        return self.last

    def density_displacement(self, strength: float, out) -> dict:
        """Positional density correction: the particle displacement d (m, on faces, into `out`) with
        div d = strength·max(ρ − 1 − deadband, 0) in liquid cells, d = −∇φ, φ = 0 at the free surface and no flux
        through solids: the same matrix as the last projection (call after it), a new right-hand side.
        FLIP packs particles into a dense skin under a free surface (ρ up to 1.14); the PI controller
        reads that as lost volume (it counts min(ρ, 1)) and answers with a divergence that inflates the
        whole body and feeds waves. Moving particles (not velocities) out of crowded cells removes the
        cause (Kugelstadt et al. 2019 solve this Poisson problem for the density error)."""
        g, prm = self.grid, self.params
        bmax = float(_density_rhs(self.mtype, g.rho, self.b, g.nc, strength * g.dx, prm.density_deadband))
        out_stats = dict(density_iters=0, density_excess=bmax / g.dx / max(strength, 1e-30))
        if bmax <= 0.0 or self.last.get("volume_control") == "sealed":
            out.fill(0.0)
            return out_stats
        if self._q_keep is None:
            self._q_keep = ti.ndarray(ti.f64, g.nc)
        self._q_keep.copy_from(self.q)                 # the projection's pressure stays readable
        iters, _ = self.solve(prm.density_tol * bmax, levels_built=self._levels_current)
        _displacement(self.dim, self.mtype, g.ctype, g.rho, g.w, self.q, out, g.res3, prm.theta_min,
                      self.theta_thin, prm.density_max_shift * g.dx)
        self.q.copy_from(self._q_keep)
        out_stats["density_iters"] = iters
        return out_stats

    def max_divergence(self) -> float:
        """max over liquid cells of Δx·|div u| (m/s), for tests and diagnostics."""
        g = self.grid
        return float(_max_divergence(self.dim, self.mtype, g.ctype, g.w, g.u, g.res3))

    # -- solver ----------------------------------------------------------------------------------
    def _build_levels(self):
        for (of, rf), (oc, rc) in zip(self.levels[:-1], self.levels[1:]):
            _mg_coarsen(self.dim, of, rf, oc, rc, self.mtype, self.diag, self.wlo)
        self.rows.build(self.mtype, self.mx, self.mr)

    def _par(self, level) -> bool:
        """Parallel loops pay ~0.1 ms to start on the CPU; small levels run faster serially (CG's vectors
        span the whole grid; a V-cycle visits only the rows that hold liquid)."""
        off, res = self.levels[level]
        return self.atomic_backend or int(np.prod(res)) >= PARALLEL_CELLS

    def _par_rows(self, level) -> bool:
        off, res = self.levels[level]
        return self.atomic_backend or self.rows.n[level] * int(res[0]) >= PARALLEL_CELLS

    def cycle(self) -> tuple:
        """This solve's V-cycle as `multigrid.vcycle`'s arguments (arrays, parallel_cells, ν, ω, coarse
        sweeps, rows, Gauss–Seidel), for a caller that runs it beside another (stokes.py)."""
        prm = self.params
        return ((self.mtype, self.diag, self.wlo, self.mx, self.mb, self.mr), PARALLEL_CELLS, prm.mg_smooth,
                prm.mg_omega, prm.mg_coarse_smooth, self.rows, prm.mg_smoother == "gauss-seidel")

    def _vcycle(self):
        """mx[level 0] ← M⁻¹ mb[level 0]: one symmetric V-cycle (or one Jacobi step)."""
        vcycle(self.dim, *self.cycle(), flat=self.atomic_backend)

    def solve(self, tol_abs: float, levels_built: bool = False) -> tuple[int, float]:
        """Solve A q = b to max|r| ≤ tol_abs by multigrid-preconditioned CG; return (iterations, max|r|).
        `levels_built`: the coarse levels already hold this A (a second right-hand side). On the CPU the
        CG vectors too are visited only on the rows that hold liquid (a pool fills a few of a tall grid's)."""
        g, nc, par, cg = self.grid, self.grid.nc, self._par(0), self.cg
        if not self.atomic_backend:
            if not levels_built:
                self._build_levels()
                self._levels_current = True
            rows, nrow, res = self.rows.rows, self.rows.n[0], g.res3
            part = self.part_rows
            parr = self._par_rows(0)
            if not parr and self.one_launch:  # every loop serial (the V-cycle's levels too: the same threshold)
                return serial.pcg(self.dim, self.cycle(), cg, res, nrow, nc, tol_abs, self.params.max_iters)

            def precond(r, r32, z):
                self._vcycle()
                return float(_precond_dot_rows(self.dim, parr, res, self.mx, z, r, rows, nrow, part))

            def apply(s, As):
                return float(_apply_dot_rows(self.dim, parr, res, self.mtype, self.diag, self.wlo, s, As, rows, nrow,
                                             part))

            return cg.solve(apply, precond, tol_abs, self.params.max_iters, rows=(rows, nrow, int(res[0])))
        built = [True] if levels_built else []

        def precond(r, r32, z):
            if not built:  # the levels are built once per A, and only if CG iterates
                self._build_levels()
                built.append(True)
                self._levels_current = True
            self._vcycle()
            return float(_precond_dot(par, self.mx, z, r, nc, self.part))

        def apply(s, As):
            return float(_apply_dot(self.dim, par, g.res3, self.mtype, self.diag, self.wlo, s, As, nc, self.part))

        return cg.solve(apply, precond, tol_abs, self.params.max_iters)
