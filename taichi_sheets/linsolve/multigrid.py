"""Geometric multigrid V-cycles on a flat level array (one home for the pressure solve and the viscous
solve's preconditioner, SPEC §14).

A level is a box of cells at offset `off` of `res` cells; its operator is a (2d + 1)-point stencil,
    (A x)_c = diag_c·x_c − Σ_a (wlo_c[a]·x_{c−e_a} + wlo_{c+e_a}[a]·x_{c+e_a}),
over the cells typed LIQUID (the unknowns; others hold 0). Restriction is the scaled transpose of
trilinear prolongation, smoothing damped Jacobi (McAdams et al. 2010) or red-black Gauss–Seidel, with
equal sweeps before and after (Gauss–Seidel: red then black before, black then red after), so a V-cycle
is a fixed symmetric operator, as CG requires. All levels live in one flat array, so kernels compile
once, not per level. The caller builds each level's types and stencil.

The loops run over x-rows (parallel over rows, serial along x): a cell's coordinates then come from
its row, not from integer divisions of its flat index (those divisions were most of a pass's cost),
and only the rows that hold unknowns are visited (`ActiveRows`), each from its first to its last
unknown (a honey rope crosses an x-row in ~5 of its 43 cells). A launch costs ~0.1–0.2 ms of
Python on the CPU, so the levels too small to be worth parallel loops run in one serial launch
(`_mg_tail`), with several independent hierarchies (the velocity components) side by side in it.
"""
import numpy as np
import taichi as ti

from ..funcs import inside, ivec3, lin, ncells, unlin

LIQUID = 1  # grid.LIQUID: the unknowns


@ti.func
def row_cell(dim: ti.template(), res, row):
    """Cell coordinates of x = 0 in row `row` of a level (rows are numbered y fastest, then z)."""
    I = ti.Vector([0] * dim)
    if ti.static(dim == 2):
        I[1] = row
    if ti.static(dim == 3):
        I[1] = row % res[1]
        I[2] = row // res[1]
    return I


@ti.func
def _apply_at(dim: ti.template(), off, res, diag: ti.template(), wlo: ti.template(), x: ti.template(), c, I):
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
def _apply(dim: ti.template(), off, res, diag: ti.template(), wlo: ti.template(), x: ti.template(), c):
    return _apply_at(dim, off, res, diag, wlo, x, c, unlin(dim, c, res))


# Each pass is a body over one cell (row, i) and one of two loops: over rows in parallel, x serial
# (CPU: no divisions per cell), or flat over every cell of the listed rows (`flat`, for GPUs, whose
# threads would otherwise number the rows, a few hundred).
@ti.func
def _residual_at(dim: ti.template(), off, res, mtype: ti.template(), diag: ti.template(), wlo: ti.template(),
                 x: ti.template(), b: ti.template(), r: ti.template(), row, I):
    c = row * res[0] + I[0]
    v = 0.0
    if mtype[off + c] == LIQUID:
        v = b[off + c] - _apply_at(dim, off, res, diag, wlo, x, c, I)
    r[off + c] = v


@ti.func
def _jacobi_at(off, res, mtype: ti.template(), diag: ti.template(), x: ti.template(), r: ti.template(), omega,
               from_zero: ti.template(), row, I):
    i = off + row * res[0] + I[0]
    if mtype[i] == LIQUID:
        base = 0.0
        if ti.static(not from_zero):
            base = x[i]
        x[i] = base + omega * r[i] / diag[i]
    else:
        x[i] = 0.0


@ti.func
def _gs_at(dim: ti.template(), off, res, mtype: ti.template(), diag: ti.template(), wlo: ti.template(),
           x: ti.template(), b: ti.template(), colour: ti.template(), from_zero: ti.template(), row, I):
    """One colour of a red-black Gauss–Seidel sweep: x_c ← (b_c + Σ w x_nb)/diag_c on the cells with
    (Σ I) % 2 == colour (their neighbours are all of the other colour, so the update is in place and
    race-free). from_zero: the other colour is taken as 0 and set to 0 (a sweep from x = 0)."""
    c = row * res[0] + I[0]
    p = 0
    for a in ti.static(range(dim)):
        p += I[a]
    if p % 2 == colour:
        v = 0.0
        if mtype[off + c] == LIQUID:
            v = b[off + c]
            if ti.static(not from_zero):
                v += diag[off + c] * x[off + c] - _apply_at(dim, off, res, diag, wlo, x, c, I)
            v /= diag[off + c]
        x[off + c] = v
    elif ti.static(from_zero):
        x[off + c] = 0.0


@ti.func
def _restrict_at(dim: ti.template(), off, res, offc, resc, mtype: ti.template(), b: ti.template(),
                 r: ti.template(), scale, row, J):
    c = row * resc[0] + J[0]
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


@ti.func
def _prolong_at(dim: ti.template(), off, res, offc, resc, mtype: ti.template(), x: ti.template(), row, I):
    c = row * res[0] + I[0]
    if mtype[off + c] == LIQUID:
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


@ti.func
def _pass(dim: ti.template(), par: ti.template(), flat: ti.template(), rows: ti.template(), ext: ti.template(),
          roff, nrow, res,
          kind: ti.template(), off, offc, resc, mtype: ti.template(), diag: ti.template(), wlo: ti.template(),
          x: ti.template(), b: ti.template(), r: ti.template(), omega, scale, opt: ti.template(),
          from_zero: ti.template()):
    """One loop over the listed rows of a level (`res`) running the body `kind`: 0 residual, 1 Jacobi,
    2 Gauss–Seidel of colour `opt`, 3 restriction to the coarse level, 4 prolongation from it."""
    if ti.static(flat):
        ti.loop_config(serialize=not par)
        for k in range(nrow * res[0]):
            row = rows[roff + k // res[0]]
            I = row_cell(dim, res, row)
            I[0] = k % res[0]
            _body(dim, kind, off, res, offc, resc, mtype, diag, wlo, x, b, r, omega, scale, opt, from_zero, row, I)
    else:
        ti.loop_config(serialize=not par)
        for k in range(nrow):
            row = rows[roff + k]
            I = row_cell(dim, res, row)
            for i in range(ext[roff + k, 0], ext[roff + k, 1]):  # the row's first to last unknown
                I[0] = i
                _body(dim, kind, off, res, offc, resc, mtype, diag, wlo, x, b, r, omega, scale, opt, from_zero,
                      row, I)


@ti.func
def _body(dim: ti.template(), kind: ti.template(), off, res, offc, resc, mtype: ti.template(), diag: ti.template(),
          wlo: ti.template(), x: ti.template(), b: ti.template(), r: ti.template(), omega, scale, opt: ti.template(),
          from_zero: ti.template(), row, I):
    if ti.static(kind == 0):
        _residual_at(dim, off, res, mtype, diag, wlo, x, b, r, row, I)
    elif ti.static(kind == 1):
        if ti.static(from_zero):
            _jacobi_at(off, res, mtype, diag, x, b, omega, True, row, I)
        else:
            _jacobi_at(off, res, mtype, diag, x, r, omega, False, row, I)
    elif ti.static(kind == 2):
        _gs_at(dim, off, res, mtype, diag, wlo, x, b, opt, from_zero, row, I)
    elif ti.static(kind == 3):
        _restrict_at(dim, offc, resc, off, res, mtype, b, r, scale, row, I)
    else:
        _prolong_at(dim, off, res, offc, resc, mtype, x, row, I)


@ti.func
def _smooth(dim: ti.template(), par: ti.template(), flat: ti.template(), rows: ti.template(), ext: ti.template(),
            roff, nrow,
            gs: ti.template(), nu: ti.template(), off, res, mtype: ti.template(), diag: ti.template(),
            wlo: ti.template(), x: ti.template(), b: ti.template(), r: ti.template(), omega, from_zero: ti.template(),
            reverse: ti.template()):
    """ν sweeps: damped Jacobi, or red-black Gauss–Seidel (red then black; `reverse`: black then red,
    the adjoint, so that pre- and post-smoothing together keep the V-cycle symmetric)."""
    for k in ti.static(range(nu)):
        if ti.static(gs):
            _pass(dim, par, flat, rows, ext, roff, nrow, res, 2, off, 0, res, mtype, diag, wlo, x, b, r, omega, 0.0,
                  ti.static(1 if reverse else 0), ti.static(from_zero and k == 0))
            _pass(dim, par, flat, rows, ext, roff, nrow, res, 2, off, 0, res, mtype, diag, wlo, x, b, r, omega, 0.0,
                  ti.static(0 if reverse else 1), False)
        else:
            if ti.static(not (from_zero and k == 0)):
                _pass(dim, par, flat, rows, ext, roff, nrow, res, 0, off, 0, res, mtype, diag, wlo, x, b, r, omega, 0.0,
                      0, False)
            _pass(dim, par, flat, rows, ext, roff, nrow, res, 1, off, 0, res, mtype, diag, wlo, x, b, r, omega, 0.0, 0,
                  ti.static(from_zero and k == 0))


@ti.func
def _down(dim: ti.template(), par: ti.template(), flat: ti.template(), gs: ti.template(), nu: ti.template(),
          rows: ti.template(), ext: ti.template(), roff, nrow, roffc, nrowc, off, res, offc, resc,
          mtype: ti.template(),
          diag: ti.template(), wlo: ti.template(), x: ti.template(), b: ti.template(), r: ti.template(), omega,
          scale):
    """Pre-smooth ν sweeps from x = 0, then restrict the residual to the coarse level's b."""
    _smooth(dim, par, flat, rows, ext, roff, nrow, gs, nu, off, res, mtype, diag, wlo, x, b, r, omega, True, False)
    _pass(dim, par, flat, rows, ext, roff, nrow, res, 0, off, 0, res, mtype, diag, wlo, x, b, r, omega, 0.0, 0, False)
    # the restriction loops over the coarse level's rows (its body's `off`/`res` are the coarse ones)
    _pass(dim, par, flat, rows, ext, roffc, nrowc, resc, 3, offc, off, res, mtype, diag, wlo, x, b, r, omega, scale, 0,
          False)


@ti.func
def _up(dim: ti.template(), par: ti.template(), flat: ti.template(), gs: ti.template(), nu: ti.template(),
        rows: ti.template(), ext: ti.template(), roff, nrow, off, res, offc, resc, mtype: ti.template(),
        diag: ti.template(),
        wlo: ti.template(), x: ti.template(), b: ti.template(), r: ti.template(), omega):
    """Add the trilinearly prolonged coarse correction, then post-smooth ν sweeps."""
    _pass(dim, par, flat, rows, ext, roff, nrow, res, 4, off, offc, resc, mtype, diag, wlo, x, b, r, omega, 0.0, 0, False)
    _smooth(dim, par, flat, rows, ext, roff, nrow, gs, nu, off, res, mtype, diag, wlo, x, b, r, omega, False, True)


@ti.func
def _coarsest(dim: ti.template(), off, res, mtype: ti.template(), diag: ti.template(), wlo: ti.template(),
              x: ti.template(), b: ti.template(), r: ti.template(), omega, sweeps):
    """A fixed number of Jacobi sweeps from zero on the (small) coarsest level (serial)."""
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


@ti.kernel
def _mg_down(dim: ti.template(), par: ti.template(), flat: ti.template(), gs: ti.template(), nu: ti.template(),
             rows: ti.types.ndarray(), ext: ti.types.ndarray(), roff: ti.i32, nrow: ti.i32, roffc: ti.i32,
             nrowc: ti.i32, off: ti.i32,
             res: ivec3, offc: ti.i32, resc: ivec3, mtype: ti.types.ndarray(), diag: ti.types.ndarray(),
             wlo: ti.types.ndarray(), x: ti.types.ndarray(), b: ti.types.ndarray(), r: ti.types.ndarray(),
             omega: ti.f32, scale: ti.f32):
    _down(dim, par, flat, gs, nu, rows, ext, roff, nrow, roffc, nrowc, off, res, offc, resc, mtype, diag, wlo, x, b, r,
          omega, scale)


@ti.kernel
def _mg_up(dim: ti.template(), par: ti.template(), flat: ti.template(), gs: ti.template(), nu: ti.template(),
           rows: ti.types.ndarray(), ext: ti.types.ndarray(), roff: ti.i32, nrow: ti.i32, off: ti.i32, res: ivec3,
           offc: ti.i32, resc: ivec3,
           mtype: ti.types.ndarray(), diag: ti.types.ndarray(), wlo: ti.types.ndarray(), x: ti.types.ndarray(),
           b: ti.types.ndarray(), r: ti.types.ndarray(), omega: ti.f32):
    _up(dim, par, flat, gs, nu, rows, ext, roff, nrow, off, res, offc, resc, mtype, diag, wlo, x, b, r, omega)


@ti.kernel
def _mg_coarsest(dim: ti.template(), off: ti.i32, res: ivec3, mtype: ti.types.ndarray(), diag: ti.types.ndarray(),
                 wlo: ti.types.ndarray(), x: ti.types.ndarray(), b: ti.types.ndarray(), r: ti.types.ndarray(),
                 omega: ti.f32, sweeps: ti.i32):
    _coarsest(dim, off, res, mtype, diag, wlo, x, b, r, omega, sweeps)


@ti.func
def _level(geo: ti.template(), l):
    return geo[l, 0], ti.Vector([geo[l, 1], geo[l, 2], geo[l, 3]]), geo[l, 4]


@ti.func
def _tail(dim: ti.template(), gs: ti.template(), nu: ti.template(), h, hier: ti.template(), geo: ti.template(),
          rows: ti.template(), ext: ti.template(), count: ti.template(), mtype: ti.template(), diag: ti.template(),
          wlo: ti.template(), x: ti.template(), b: ti.template(), r: ti.template(), omega, scale, coarse_sweeps):
    """Hierarchy h's V-cycle from its first serial level (hier: finest level's index, level count,
    first serial level) down to the coarsest and back, serially."""
    l0, L, first = hier[h, 0], hier[h, 1], hier[h, 2]
    for l in range(first, L - 1):
        of, rf, ro = _level(geo, l0 + l)
        oc, rc, rc0 = _level(geo, l0 + l + 1)
        _down(dim, False, False, gs, nu, rows, ext, ro, count[l0 + l], rc0, count[l0 + l + 1], of, rf, oc, rc, mtype,
              diag, wlo, x, b, r, omega, scale)
    oz, rz, _ = _level(geo, l0 + L - 1)
    if L == 1:  # a single level: one Jacobi step
        _coarsest(dim, oz, rz, mtype, diag, wlo, x, b, r, 1.0, 1)
    else:
        _coarsest(dim, oz, rz, mtype, diag, wlo, x, b, r, omega, coarse_sweeps)
    for j in range(L - 1 - first):
        l = L - 2 - j
        of, rf, ro = _level(geo, l0 + l)
        oc, rc, _ = _level(geo, l0 + l + 1)
        _up(dim, False, False, gs, nu, rows, ext, ro, count[l0 + l], of, rf, oc, rc, mtype, diag, wlo, x, b, r, omega)


@ti.kernel
def _mg_tail(dim: ti.template(), gs: ti.template(), nu: ti.template(), many: ti.template(), nh: ti.i32,
             hier: ti.types.ndarray(), geo: ti.types.ndarray(), rows: ti.types.ndarray(), ext: ti.types.ndarray(),
             count: ti.types.ndarray(),
             mtype: ti.types.ndarray(), diag: ti.types.ndarray(), wlo: ti.types.ndarray(), x: ti.types.ndarray(),
             b: ti.types.ndarray(), r: ti.types.ndarray(), omega: ti.f32, scale: ti.f32, coarse_sweeps: ti.i32):
    """Each hierarchy's serial levels (`_tail`), the hierarchies side by side (`many`: one thread each),
    all in one launch: a launch with a dozen ndarrays costs ~0.2 ms of Python on this CPU, more than a
    small level's sweeps (the honey scene's three velocity V-cycles took 7 of a MINRES iteration's
    15 ms as 21 launches)."""
    if ti.static(many):
        ti.loop_config(block_dim=1)
    else:
        ti.loop_config(serialize=True)
    for h in range(nh):
        _tail(dim, gs, nu, h, hier, geo, rows, ext, count, mtype, diag, wlo, x, b, r, omega, scale, coarse_sweeps)


@ti.kernel
def _mg_tail2(dim: ti.template(), gs: ti.template(), nu: ti.template(), nh: ti.i32, hier: ti.types.ndarray(),
              geo: ti.types.ndarray(), rows: ti.types.ndarray(), ext: ti.types.ndarray(), count: ti.types.ndarray(),
              mtype: ti.types.ndarray(), diag: ti.types.ndarray(), wlo: ti.types.ndarray(), x: ti.types.ndarray(),
              b: ti.types.ndarray(), r: ti.types.ndarray(), omega: ti.f32, coarse_sweeps: ti.i32,
              gs2: ti.template(), nu2: ti.template(), nh2: ti.i32, hier2: ti.types.ndarray(),
              geo2: ti.types.ndarray(), rows2: ti.types.ndarray(), ext2: ti.types.ndarray(), count2: ti.types.ndarray(),
              mtype2: ti.types.ndarray(), diag2: ti.types.ndarray(), wlo2: ti.types.ndarray(),
              x2: ti.types.ndarray(), b2: ti.types.ndarray(), r2: ti.types.ndarray(), omega2: ti.f32,
              coarse_sweeps2: ti.i32, scale: ti.f32):
    """`_mg_tail` for two sets of hierarchies on their own arrays (a Stokes preconditioner's velocity
    components and its pressure) in one launch, one thread per hierarchy: the launch saved, and the
    threads kept busy (3 velocity hierarchies alone leave one of 2 cores idle half the time)."""
    ti.loop_config(block_dim=1)
    for h in range(nh + nh2):
        if h < nh:
            _tail(dim, gs, nu, h, hier, geo, rows, ext, count, mtype, diag, wlo, x, b, r, omega, scale, coarse_sweeps)
        else:
            _tail(dim, gs2, nu2, h - nh, hier2, geo2, rows2, ext2, count2, mtype2, diag2, wlo2, x2, b2, r2, omega2, scale,
                  coarse_sweeps2)


@ti.kernel
def _collect_rows(nl: ti.i32, geo: ti.types.ndarray(), mtype: ti.types.ndarray(), rows: ti.types.ndarray(),
                  ext: ti.types.ndarray(), count: ti.types.ndarray(), x: ti.types.ndarray(), r: ti.types.ndarray()):
    """List, in order, each level's x-rows that hold an unknown, each with the x-range from its first
    to its last unknown (one thread per level, serial within: a few thousand rows); and clear the
    V-cycle's x and r. One launch for every level (a launch costs more than a small level's rows)."""
    for i in range(x.shape[0]):
        x[i] = 0.0
    for i in range(r.shape[0]):
        r[i] = 0.0
    ti.loop_config(block_dim=1)
    for level in range(nl):
        off, nx, nrows, roff = geo[level, 0], geo[level, 1], geo[level, 2] * geo[level, 3], geo[level, 4]
        n = 0
        for row in range(nrows):
            lo, hi = nx, 0
            for i in range(nx):
                if mtype[off + row * nx + i] == LIQUID:
                    lo = ti.min(lo, i)
                    hi = i + 1
            if hi > 0:
                rows[roff + n] = row
                ext[roff + n, 0] = lo
                ext[roff + n, 1] = hi
                n += 1
        count[level] = n


class ActiveRows:
    """Per level of one or more independent hierarchies (e.g. one per velocity component, their levels
    in one flat array: `ActiveRows(levels_u, levels_v, ...)`), the x-rows that hold unknowns: a
    V-cycle visits only them, from each one's first to its last unknown. The cells left out must hold
    x = r = 0 (prolongation and restriction read them; the passes would only write 0 there), which
    `build` arranges by clearing the V-cycle's x and r, so build once per operator, after its levels
    are typed."""

    def __init__(self, levels, *more):
        self.hierarchies = [list(h) for h in (levels,) + more]
        self.levels = [lv for h in self.hierarchies for lv in h]
        self.offs, total = [], 0
        for off, res in self.levels:
            self.offs.append(total)
            total += int(res[1]) * int(res[2])
        self.rows = ti.ndarray(ti.i32, max(total, 1))
        self.ext = ti.ndarray(ti.i32, (max(total, 1), 2))  # per listed row: x of its first and last unknown + 1
        self.count = ti.ndarray(ti.i32, len(self.levels))
        self.n = [0] * len(self.levels)
        self.geo = ti.ndarray(ti.i32, (len(self.levels), 5))  # per level: offset, res, first row (for _mg_tail)
        self.geo.from_numpy(np.array([[off, *[int(v) for v in res], ro] for (off, res), ro in
                                      zip(self.levels, self.offs)], dtype=np.int32).reshape(len(self.levels), 5))
        self.start = np.cumsum([0] + [len(h) for h in self.hierarchies])[:-1].tolist()  # each one's finest level
        self.hier = ti.ndarray(ti.i32, (len(self.hierarchies), 3))  # start, level count, first serial level
        self._hier = None

    def build(self, mtype, x, r) -> None:
        _collect_rows(len(self.levels), self.geo, mtype, self.rows, self.ext, self.count, x, r)
        self.n = [int(v) for v in self.count.to_numpy()]

    def cells(self, level: int) -> int:
        """The cells a pass over `level` (an index into `levels`) visits: its active rows in full."""
        return self.n[level] * int(self.levels[level][1][0])

    def _serial_from(self, first: list) -> None:
        """Tell _mg_tail where each hierarchy's serial levels begin (uploaded only when that changes)."""
        h = np.array([[s, len(lv), f] for s, lv, f in zip(self.start, self.hierarchies, first)], dtype=np.int32)
        if self._hier is None or not np.array_equal(h, self._hier):
            self.hier.from_numpy(h)
            self._hier = h


def vcycle(dim: int, arrays, parallel_cells: int, nu: int, omega: float, coarse_sweeps: int, active: ActiveRows,
           gs: bool = False, flat: bool = False, also: tuple | None = None) -> None:
    """mx ← M⁻¹ mb on the finest level of each of `active`'s hierarchies: one symmetric V-cycle (one
    Jacobi step where a hierarchy has a single level). `arrays` = (mtype, diag, wlo, mx, mb, mr); a
    level's loops run in parallel where they visit ≥ `parallel_cells` cells (the finest levels, one
    launch each per hierarchy), the coarser ones serially, every hierarchy's in one launch (_mg_tail);
    `gs`: red-black Gauss–Seidel smoothing (ω unused), else damped Jacobi; `flat`: one thread per
    cell (GPUs), not per row, every level in parallel. `also`: a second, independent V-cycle on its own
    arrays, given as this function's arguments (arrays, parallel_cells, nu, omega, coarse_sweeps,
    active, gs), run alongside: its serial levels share this one's _mg_tail launch."""
    scale = 4.0 / 2 ** dim
    cycles = [(arrays, parallel_cells, nu, omega, coarse_sweeps, active, gs)] + ([tuple(also)] if also else [])
    firsts = []
    for arr, pcells, nu_, om, _, act, gs_ in cycles:
        rows, ro, nr = act.rows, act.offs, act.n
        fs = []
        for s, lv in zip(act.start, act.hierarchies):
            npar = 0
            while npar < len(lv) - 1 and (flat or act.cells(s + npar) >= pcells):
                npar += 1
            fs.append(npar)
            for l in range(s, s + npar):
                (of, rf), (oc, rc) = act.levels[l], act.levels[l + 1]
                _mg_down(dim, True, bool(flat), bool(gs_), nu_, rows, act.ext, ro[l], nr[l], ro[l + 1], nr[l + 1], of, rf, oc,
                         rc, *arr, om, scale)
        firsts.append(fs)
    if flat:
        for (arr, _, _, om, csw, act, _), fs in zip(cycles, firsts):
            for lv in act.hierarchies:
                off, res = lv[-1]
                _mg_coarsest(dim, off, res, *arr, om if len(lv) > 1 else 1.0, csw if len(lv) > 1 else 1)
    else:
        for (_, _, _, _, _, act, _), fs in zip(cycles, firsts):
            act._serial_from(fs)
        if len(cycles) == 1:
            _mg_tail(dim, bool(gs), nu, len(firsts[0]) > 1, len(firsts[0]), active.hier, active.geo, active.rows,
                     active.ext, active.count, *arrays, omega, scale, coarse_sweeps)
        else:
            (arr2, _, nu2, om2, csw2, act2, gs2) = cycles[1]
            _mg_tail2(dim, bool(gs), nu, len(firsts[0]), active.hier, active.geo, active.rows, active.ext,
                      active.count, *arrays,
                      omega, coarse_sweeps, bool(gs2), nu2, len(firsts[1]), act2.hier, act2.geo, act2.rows,
                      act2.ext, act2.count, *arr2, om2, csw2, scale)
    for (arr, _, nu_, om, _, act, gs_), fs in zip(cycles, firsts):
        for s, npar in zip(act.start, fs):
            for l in range(s + npar - 1, s - 1, -1):
                (of, rf), (oc, rc) = act.levels[l], act.levels[l + 1]
                _mg_up(dim, True, bool(flat), bool(gs_), nu_, act.rows, act.ext, act.offs[l], act.n[l], of, rf, oc, rc, *arr,
                       om)


def hierarchy(res, offset: int = 0, max_levels: int = 12, dim: int = 3) -> tuple[list, int]:
    """Levels [(offset, res3)] halving `res` (rounding up) until a side reaches 4 cells; and the end offset."""
    levels, res, off = [], list(res), offset
    while True:
        levels.append((off, tuple(res) + (1,) * (3 - dim)))
        off += int(np.prod(res))
        if len(levels) >= max_levels or min(res) <= 4:
            break
        res = [(r + 1) // 2 for r in res]
    return levels, off
