"""Thin-sheet preservation (SPEC §1.5 and §2): particle insertion where the sheet is stretched thin
(Ando Alg. 1, Eq. 21–23) and removal where inserted particles crowd or are no longer needed (Eq. 24),
on the density, normals and THIN flags `anisotropy.Anisotropy` measured (Eq. 12, 17–20).

Everything runs in parallel kernels over the shared cell sort. Deterministic throughout: counts
are integer atomics, output slots come from prefix scans, random removals from a hash of (seed,
substep, particle), so one seed reproduces a run bit for bit.
"""
import taichi as ti

from .funcs import cell_of, hash01, ivec3, lin, row_span, rows_begin
from .neighbors import CellSort
from .particles import DEAD, INSERTED, LIQUID_MASK, THIN

BRUTE_CANDIDATES = 1024  # up to this many insertion candidates, thinning skips their sort (see _thin_round)


@ti.func
def _cell_of(dim: ti.template(), xp, dx, res):
    return lin(dim, cell_of(dim, xp, dx, res), res)

@ti.kernel
def _remove(x: ti.types.ndarray(), m: ti.types.ndarray(), fl: ti.types.ndarray(), n: ti.i32,
            rho: ti.types.ndarray(), near: ti.types.ndarray(), near_d2: ti.types.ndarray(),
            mark: ti.types.ndarray(), rho_max: ti.f32, dist2: ti.f32, prob: ti.f32, seed: ti.i32,
            step: ti.i32) -> ti.i32:
    """Eq. 24: an inserted particle that is no longer needed (ρ > 0.3 and not thin) or crowds a
    neighbour (closer than β_dist·d0) goes with probability 0.5 per step; its mass goes to its
    nearest neighbour (a serial pass in index order, so the sums are reproducible and a particle
    never hands mass to one removed before it)."""
    for i in range(n):
        mark[i] = 0
        if (fl[i] & INSERTED) != 0 and near[i] >= 0:
            unneeded = rho[i] > rho_max and (fl[i] & THIN) == 0
            if (unneeded or near_d2[i] < dist2) and hash01(seed, step, i) < prob:
                mark[i] = 1
    removed = 0
    ti.loop_config(serialize=True)
    for i in range(n):
        if mark[i] != 0:
            j = near[i]
            if (fl[j] & DEAD) == 0:
                m[j] += m[i]
                m[i] = 0.0
                fl[i] = DEAD
                removed += 1
    return removed


@ti.func
def _eligible(fl: ti.template(), m: ti.template(), lvl: ti.template(), j, min_mass):
    """Alive, unit level and heavy enough to parent an insertion (evaluated without branches)."""
    return ((fl[j] & DEAD) == 0) & (lvl[j] == 1) & (m[j] >= min_mass)


@ti.kernel
def _candidates(dim: ti.template(), write: ti.template(), x: ti.types.ndarray(), v: ti.types.ndarray(),
                m: ti.types.ndarray(), lvl: ti.types.ndarray(), fl: ti.types.ndarray(), n: ti.i32,
                rho: ti.types.ndarray(), start: ti.types.ndarray(), solid: ti.types.ndarray(), res: ivec3,
                dx: ti.f32, dmin: ti.f32, dmax: ti.f32, min_mass: ti.f32, ccount: ti.types.ndarray(),
                coff: ti.types.ndarray(), cx: ti.types.ndarray(), cv: ti.types.ndarray(),
                cprio: ti.types.ndarray(), cpi: ti.types.ndarray(), cpj: ti.types.ndarray()):
    """Alg. 1 candidates: pairs (i thin, j any unit neighbour) at β_min·d0 < r < β_max·d0 that
    separate, (x_j − x_i)·(u_j − u_i) > 0, with an empty midpoint (Eq. 23). A pair of two thin
    particles is counted once (from the lower index). The first pass counts per particle; the
    second (`write`) runs over the few particles `_cand_list` found with candidates (n of them,
    indices in ccount) and writes at their offsets: a deterministic order with no atomics."""
    for t in range(n):
        i = t
        k = 0
        go = True
        if ti.static(write):
            i = ccount[t]  # a particle the counting pass found candidates for
        else:
            go = (fl[i] & THIN) != 0 and _eligible(fl, m, lvl, i, min_mass)
        if go:
            xi, vi = x[i], v[i]
            last, last2 = i, i  # the last two blockers found (i never blocks: its pairs are ≥ 2·β_min·d0 long)
            lo, hi = rows_begin(dim, xi, dmax, dx, res)
            for ra in range(lo[0], hi[0] + 1):
                for rb in range(lo[1], hi[1] + 1):
                    p0, p1 = row_span(dim, ra, rb, xi, dmax, dx, res, start)
                    for j in range(p0, p1):
                        d = x[j] - xi
                        r2 = d.norm_sqr()
                        # below 2·β_min·d0 the midpoint lies within β_min·d0 of x_i itself, so
                        # Eq. 23 fails: those pairs are out before the costly midpoint query. The
                        # tests are evaluated without branches (a pair passes one in 3 or fewer, in
                        # no predictable order), then one branch for the rare pair that passes all
                        ok = (r2 > 4.0 * dmin * dmin) & (r2 < dmax * dmax) & (j != i) & \
                            _eligible(fl, m, lvl, j, min_mass) & (d.dot(v[j] - vi) > 0.0) & \
                            (((fl[j] & THIN) == 0) | (j > i))  # two thin ones: counted from the lower index
                        if ok:
                            mid = xi + 0.5 * d
                            if solid[_cell_of(dim, mid, dx, res)] != 0:
                                ok = False
                            elif (x[last] - mid).norm_sqr() < dmin * dmin and m[last] > 0.0:
                                ok = False  # the previous midpoint's blocker blocks this one too
                            elif (x[last2] - mid).norm_sqr() < dmin * dmin and m[last2] > 0.0:
                                ok = False
                            else:  # Eq. 23: no particle within β_min·d0 of the midpoint
                                lo2, hi2 = rows_begin(dim, mid, dmin, dx, res)
                                for sa in range(lo2[0], hi2[0] + 1):
                                    for sb in range(lo2[1], hi2[1] + 1):
                                        q0, q1 = row_span(dim, sa, sb, mid, dmin, dx, res, start)
                                        for q in range(q0, q1):
                                            if m[q] > 0.0 and (x[q] - mid).norm_sqr() < dmin * dmin:
                                                ok = False
                                                last2 = last
                                                last = q
                                                break
                                        if not ok:
                                            break
                                    if not ok:
                                        break
                        if ok:
                            if ti.static(write):
                                s = coff[t] + k
                                cx[s] = xi + 0.5 * d
                                cv[s] = 0.5 * (vi + v[j])
                                cprio[s] = 0.5 * (rho[i] + rho[j])  # lowest density first (Eq. 21)
                                cpi[s] = i
                                cpj[s] = j
                            k += 1
        if ti.static(not write):
            ccount[i] = k


@ti.kernel
def _cand_list(ccount: ti.types.ndarray(), n: ti.i32, coff: ti.types.ndarray(), stats: ti.types.ndarray()) -> ti.i32:
    """The particles with candidates (a few hundred of ~10⁵), in index order, and their output
    offsets: one serial pass in place of a parallel scan and a second pass over every particle.
    On return ccount[0:k] holds their indices, coff[0:k] the offsets (k in stats[1]); returns the
    candidate total."""
    k = 0
    total = 0
    ti.loop_config(serialize=True)
    for i in range(n):
        c = ccount[i]
        if c > 0:
            ccount[k] = i  # k ≤ i: overwrites only counts already read
            coff[k] = total
            total += c
            k += 1
    stats[1] = k
    return total


@ti.func
def _before(cprio: ti.template(), cpi: ti.template(), cpj: ti.template(), e, c):
    """Candidate e comes before c: lower density, ties broken by the parent pair (not by the
    position in the array, so the order of the candidates does not change the outcome)."""
    return cprio[e] < cprio[c] or (cprio[e] == cprio[c] and (cpi[e] < cpi[c] or (cpi[e] == cpi[c] and
                                                                                   cpj[e] < cpj[c])))


@ti.kernel
def _thin_round(dim: ti.template(), brute: ti.template(), cx: ti.types.ndarray(), cprio: ti.types.ndarray(),
                cpi: ti.types.ndarray(), cpj: ti.types.ndarray(), nc: ti.i32, start: ti.types.ndarray(), res: ivec3,
                dx: ti.f32, r: ti.f32, state: ti.types.ndarray(), state2: ti.types.ndarray()) -> ti.i32:
    """One round of the Poisson-disk thinning (Eq. 21–22) as a parallel maximal independent set:
    an undecided candidate is accepted when it comes first (`_before`) among the undecided
    candidates within r and no accepted one is within r; candidates within r of an accepted one
    are rejected. Like the serial greedy walk it keeps accepted points ≥ r apart, leaves no
    rejected point without an accepted one within r, and prefers the lowest densities. With
    `brute` (few candidates) each tests all others instead of a sorted neighbourhood."""
    for c in range(nc):
        s = state[c]
        if s == 0:
            xc = cx[c]
            lowest = True
            near_acc = False
            if ti.static(brute):
                for e in range(nc):
                    if e != c and (cx[e] - xc).norm_sqr() < r * r:
                        if state[e] == 1:
                            near_acc = True
                        elif state[e] == 0 and _before(cprio, cpi, cpj, e, c):
                            lowest = False
            else:
                lo, hi = rows_begin(dim, xc, r, dx, res)
                for ra in range(lo[0], hi[0] + 1):
                    for rb in range(lo[1], hi[1] + 1):
                        p0, p1 = row_span(dim, ra, rb, xc, r, dx, res, start)
                        for e in range(p0, p1):
                            if e != c and (cx[e] - xc).norm_sqr() < r * r:
                                if state[e] == 1:
                                    near_acc = True
                                elif state[e] == 0 and _before(cprio, cpi, cpj, e, c):
                                    lowest = False
            if near_acc:
                s = 2
            elif lowest:
                s = 1
        state2[c] = s
    undecided = 0
    ti.loop_config(serialize=brute)  # a parallel loop costs ~0.1 ms to start: more than a few candidates
    for c in range(nc):
        state[c] = state2[c]
        if state2[c] == 0:
            undecided += 1
    return undecided


@ti.kernel
def _accept_count(cpi: ti.types.ndarray(), cpj: ti.types.ndarray(), nc: ti.i32, state: ti.types.ndarray(),
                  acc: ti.types.ndarray(), aoff: ti.types.ndarray(), kpar: ti.types.ndarray(), n: ti.i32) -> ti.i32:
    """How many accepted insertions each parent is in (kpar), and the accepted candidates' output
    slots (aoff, in candidate order: one serial pass, cheaper than a parallel scan for the few
    hundred to thousands of candidates a substep has). Returns how many were accepted."""
    for i in range(n):
        kpar[i] = 0
    total = 0
    ti.loop_config(serialize=True)
    for c in range(nc):
        aoff[c] = total
        a = 1 if state[c] == 1 else 0
        acc[c] = a
        if a:
            kpar[cpi[c]] += 1
            kpar[cpj[c]] += 1
            total += 1
    return total


@ti.kernel
def _insert(x: ti.types.ndarray(), v: ti.types.ndarray(), m: ti.types.ndarray(), lvl: ti.types.ndarray(),
            fl: ti.types.ndarray(), stretch: ti.types.ndarray(), axes: ti.types.ndarray(), af: ti.types.ndarray(),
            n: ti.i32,
            cx: ti.types.ndarray(), cv: ti.types.ndarray(), cpi: ti.types.ndarray(), cpj: ti.types.ndarray(),
            nc: ti.i32, acc: ti.types.ndarray(), aoff: ti.types.ndarray(), kpar: ti.types.ndarray()):
    """Alg. 1 mass bookkeeping: a parent in k accepted insertions gives each child m/(k+2) and keeps
    the rest (k = 1: the paper's 1/3 and 2/3), so the total is conserved to round-off."""
    ti.loop_config(serialize=True)  # a few hundred to thousands: cheaper than starting a parallel loop
    for c in range(nc):
        if acc[c]:
            i, j = cpi[c], cpj[c]
            t = n + aoff[c]
            x[t] = cx[c]
            v[t] = cv[c]
            m[t] = m[i] / (kpar[i] + 2) + m[j] / (kpar[j] + 2)
            lvl[t] = 1
            fl[t] = INSERTED | THIN | (fl[i] & LIQUID_MASK)  # the first parent's liquid
            stretch[t] = stretch[i]
            axes[t] = axes[i]
            af[t] = 0.5 * (af[i] + af[j])  # APIC's affine velocity (transfer = apic): the parents'
    for i in range(n):
        if kpar[i] > 0:
            k = kpar[i]
            m[i] = m[i] - k * (m[i] / (k + 2))


@ti.kernel
def _permute(src: ti.types.ndarray(), n: ti.i32, x: ti.types.ndarray(), v: ti.types.ndarray(),
             prio: ti.types.ndarray(), pi: ti.types.ndarray(), pj: ti.types.ndarray(), x2: ti.types.ndarray(),
             v2: ti.types.ndarray(), prio2: ti.types.ndarray(), pi2: ti.types.ndarray(), pj2: ti.types.ndarray()):
    for d in range(n):
        s = src[d]
        x2[d] = x[s]
        v2[d] = v[s]
        prio2[d] = prio[s]
        pi2[d] = pi[s]
        pj2[d] = pj[s]


CANDIDATE_ATTRS = ("x", "v", "prio", "pi", "pj")


class Candidates:
    """Alg. 1's insertion candidates: the pair's midpoint x (m) and mean velocity v (m/s), its
    priority prio (the parents' mean density: lowest first, Eq. 21) and the parents pi, pj
    (particle indices). Two buffers, so `sort` can put them in cell order for the thinning."""

    def __init__(self, dim: int, capacity: int = 1024):
        self.dim, self.n, self.capacity = dim, 0, 0
        self.reserve(capacity)

    def reserve(self, n: int) -> None:
        if n > self.capacity:
            cap = int(max(n, 1.5 * self.capacity))
            d = self.dim
            self.capacity = cap
            self.front, self.back = ({"x": ti.Vector.ndarray(d, ti.f32, cap), "v": ti.Vector.ndarray(d, ti.f32, cap),
                                      "prio": ti.ndarray(ti.f32, cap), "pi": ti.ndarray(ti.i32, cap),
                                      "pj": ti.ndarray(ti.i32, cap)} for _ in range(2))

    def __getattr__(self, name):
        if name in CANDIDATE_ATTRS:
            return self.__dict__["front"][name]
        raise AttributeError(name)

    def sort(self, cells) -> None:
        """Into cell order on `cells` (a CellSort of their own: the particles' stays as it is)."""
        src = cells.order(self.x, self.n)
        _permute(src, self.n, *(self.front[a] for a in CANDIDATE_ATTRS), *(self.back[a] for a in CANDIDATE_ATTRS))
        self.front, self.back = self.back, self.front


class Sheets:
    """Insertion (Alg. 1) and removal (Eq. 24) on the analysis of `aniso` (an `Anisotropy`: ρ,
    nearest neighbours, THIN flags). Work arrays are sized to the particle capacity once and grown
    rarely."""

    def __init__(self, dim: int, grid, params, aniso, seed: int = 0):
        self.dim, self.grid, self.prm, self.seed = dim, grid, params, int(seed)
        self.aniso = aniso
        self.dx, self.d0 = grid.dx, 0.5 * grid.dx
        self.stats = ti.ndarray(ti.i32, 2)    # [1]: particles with candidates (see _cand_list)
        self.cap = 0
        self.cand = Candidates(dim)
        self.csort = CellSort(dim, grid.res, grid.dx)
        self.steps = 0
        self.n_accepted = 0

    def _ensure(self, cap):
        if cap > self.cap:
            self.cap = cap
            self.mark = ti.ndarray(ti.i32, cap)            # removal marks
            self.ccount = ti.ndarray(ti.i32, cap + 1)
            self.coff = ti.ndarray(ti.i32, cap + 2)
            self.kpar = ti.ndarray(ti.i32, cap)

    def remove(self, p) -> int:
        """Eq. 24; returns how many particles were flagged DEAD (the next sort drops them)."""
        prm, a = self.prm, self.aniso
        self._ensure(p.capacity)
        k = _remove(p.x, p.m, p.flags, p.n, a.rho, a.near, a.near_d2, self.mark, prm.remove_density,
                    (prm.beta_dist * self.d0) ** 2, prm.remove_probability, self.seed, self.steps)
        return k

    def select(self, p, cells) -> int:
        """Alg. 1 candidates and their Poisson-disk thinning; `append` then adds the accepted ones
        (split so the position correction can run in between on the same sorted snapshot)."""
        cells.require_fresh(p, "the sheet insertion (Alg. 1)")
        prm, g, d = self.prm, self.grid, self.dim
        self._ensure(p.capacity)
        dmin, dmax = prm.beta_min * self.d0, prm.beta_max * self.d0
        c = self.cand
        common = (p.x, p.v, p.m, p.level, p.flags, p.n, self.aniso.rho, cells.start, g.solid_cell, g.res3, self.dx,
                  dmin, dmax, prm.min_mass, self.ccount, self.coff)
        _candidates(d, False, *common, c.x, c.v, c.prio, c.pi, c.pj)
        nc = _cand_list(self.ccount, p.n, self.coff, self.stats)
        c.n = 0
        if nc == 0:
            return 0
        c.reserve(nc)
        k = int(self.stats[1])
        common = common[:5] + (k,) + common[6:]
        _candidates(d, True, *common, c.x, c.v, c.prio, c.pi, c.pj)
        c.n = nc
        brute = nc <= BRUTE_CANDIDATES
        if not brute:
            c.sort(self.csort)
        self._ensure_cand(c.capacity)
        r = prm.poisson_radius * self.d0
        for _ in range(64):  # rounds, not candidates: each round accepts every local minimum
            if _thin_round(d, brute, c.x, c.prio, c.pi, c.pj, nc, self.csort.start, g.res3, self.dx, r,
                           self.cstate, self.cstate2) == 0:
                break
        self.n_accepted = k = _accept_count(c.pi, c.pj, nc, self.cstate, self.cacc, self.caoff, self.kpar, p.n)
        return k

    def append(self, p) -> int:
        """Add the particles `select` accepted after p.n, taking mass from their parents."""
        k, self.n_accepted = self.n_accepted, 0
        if k:
            c, n0 = self.cand, p.n
            p.reserve(n0 + k)
            _insert(p.x, p.v, p.m, p.level, p.flags, p.stretch, p.axes, p.c, n0, c.x, c.v, c.pi, c.pj, c.n,
                    self.cacc, self.caoff, self.kpar)
            p.n = n0 + k
        return k

    def _ensure_cand(self, cap):
        if getattr(self, "ccap", 0) < cap:
            self.ccap = cap
            self.cstate = ti.ndarray(ti.i32, cap)   # 0 undecided, 1 accepted, 2 rejected
            self.cstate2 = ti.ndarray(ti.i32, cap)
            self.cacc = ti.ndarray(ti.i32, cap + 1)
            self.caoff = ti.ndarray(ti.i32, cap + 2)
        self.cstate.fill(0)
