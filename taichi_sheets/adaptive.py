"""Adaptive sampling (Ando Alg. 2, SPEC §3): particles deep in the liquid merge, merged ones split
again near its surface.

Only the surface needs 2^d particles per cell: it is what the sheet stage, the mesher and the
free-surface pressure see. Deep liquid only has to carry its velocity, which one particle per
cell does (the P2G support grows with the level, Ando Eq. 11). The deep zone is measured in cells
of the last classification (Eq. 15): a particle merges when every cell within `merge_depth` of its
own is liquid, a merged one splits when any cell within `split_depth` is not (air, solid, or the
domain's walls): the band between gives hysteresis, so a particle does not flip every substep.

Merging takes mutual-nearest pairs closer than Δx while ℓ_i + ℓ_j ≤ ℓ_max: mass and level add,
position and velocity are mass-weighted (mass and momentum exact; the pair's kinetic energy of
relative motion is lost, which deep in a smooth flow is small). Splitting puts ℓ unit particles at
reproducible random points within the radius r = d0·ℓ^(1/d) around the merged one, centred on it,
with its velocity (mass and momentum exact; the last child takes the mass's remainder). (Children on
the unit lattice block a full merge came from did not help: the 2D dam break lost 1.2 % of its
volume by T = 3 against 1.1 % with random points.)
Both work on the cell-sorted particles; the caller re-sorts when anything changed, so every later
stage sees a sorted, compact set.
"""
import numpy as np
import taichi as ti

from .bubbles import BUBBLE
from .funcs import cell_of, hash01, inside, ivec3, lin, ncells, unlin
from .grid import LIQUID
from .neighbors import _exclusive_scan
from .particles import DEAD, INSERTED, LIQUID_MASK, TRANSIENT

BIG = 1 << 20
NO_MERGE = DEAD | INSERTED | BUBBLE  # inserted particles are the sheet stage's (Eq. 24 removes them)


def level_max(dim: int, requested: int) -> int:
    """ℓ_max: the request, or the paper's 8 (3D) / 4 (2D): one particle per cell."""
    return int(requested) if requested > 0 else 2 ** dim


@ti.kernel
def _depth_init(ctype: ti.types.ndarray(), depth: ti.types.ndarray()):
    for c in ctype:
        depth[c] = ti.select(ctype[c] == LIQUID, BIG, 0)


@ti.kernel
def _depth_pass(dim: ti.template(), depth: ti.types.ndarray(), res: ivec3, k: ti.i32):
    """Cells at Chebyshev distance k from the nearest non-liquid cell (outside the domain counts as
    a wall, so not liquid). A cell set to k this pass is never read as k − 1, so the pass races with
    nothing."""
    for c in range(ncells(dim, res)):
        if depth[c] == BIG:
            I = unlin(dim, c, res)
            hit = False
            for o in ti.static(ti.grouped(ti.ndrange(*([(-1, 2)] * dim)))):
                J = I + o
                if not inside(dim, J, res):
                    hit = True
                elif depth[lin(dim, J, res)] == k - 1:
                    hit = True
            if hit:
                depth[c] = k


@ti.kernel
def _nearest(dim: ti.template(), x: ti.types.ndarray(), m: ti.types.ndarray(), lvl: ti.types.ndarray(),
             fl: ti.types.ndarray(), n: ti.i32, start: ti.types.ndarray(), depth: ti.types.ndarray(),
             res: ivec3, dx: ti.f32, merge_depth: ti.i32, lmax: ti.i32, step: ti.i32, nn: ti.types.ndarray()):
    """nn[i]: i's nearest merge partner within Δx (−1: none): both in the deep zone, alive, carrying
    liquid mass, of the same liquid, with ℓ_i + ℓ_j ≤ ℓ_max. Distances equal to 1e-4 (a lattice's
    neighbours) go to the pair with the lower hash of both indices: a symmetric key, so about half
    of a lattice pairs up in one round (a tie to the lower index rarely makes a pair mutual)."""
    for i in range(n):
        nn[i] = -1
        I = cell_of(dim, x[i], dx, res)
        if (fl[i] & NO_MERGE) == 0 and m[i] > 0.0 and lvl[i] < lmax and depth[lin(dim, I, res)] >= merge_depth:
            best, best_d2, best_h = -1, dx * dx, 2.0
            for o in ti.static(ti.grouped(ti.ndrange(*([(-1, 2)] * dim)))):
                J = I + o  # in the deep zone: neighbours are inside the domain
                c = lin(dim, J, res)
                if depth[c] >= merge_depth:
                    for j in range(start[c], start[c + 1]):
                        if j != i and (fl[j] & NO_MERGE) == 0 and m[j] > 0.0 and lvl[i] + lvl[j] <= lmax and \
                                (fl[j] & LIQUID_MASK) == (fl[i] & LIQUID_MASK):
                            d2 = (x[j] - x[i]).norm_sqr()
                            if d2 < best_d2 * (1.0 + 1e-4):
                                h = hash01(ti.min(i, j), ti.max(i, j), step)
                                if d2 < best_d2 * (1.0 - 1e-4) or h < best_h:
                                    best, best_d2, best_h = j, ti.min(d2, best_d2), h
            nn[i] = best


@ti.kernel
def _fill_deep(dim: ti.template(), x: ti.types.ndarray(), lvl: ti.types.ndarray(), n: ti.i32,
               ctype: ti.types.ndarray(), rho: ti.types.ndarray(), mark: ti.types.ndarray(), res: ivec3, dx: ti.f32):
    """ρ = 1 in the liquid cells a merged particle's density kernel reaches (its cell and the
    neighbours) when all their neighbours are liquid too (beyond a wall counts as liquid, as the
    density's mirror images do). Merged particles, one per cell at ℓ_max, make the B-spline density
    lumpy (±3 % in a resting 2D tank): Σ min(ρ, 1) read the lumps as lost volume (0.7 %) and the
    volume controller stirred the tank to 1.6 cm/s. Elsewhere ρ stays as measured: clamping every
    deep cell hid FLIP's compaction from the density correction (the 2D dam break then lost 0.87 %
    of its volume by T = 3, against 0.13 % without)."""
    for c in range(ncells(dim, res)):
        mark[c] = 0
    for i in range(n):
        if lvl[i] > 1:
            I = cell_of(dim, x[i], dx, res)
            for o in ti.static(ti.grouped(ti.ndrange(*([(-1, 2)] * dim)))):
                J = I + o
                if inside(dim, J, res):
                    mark[lin(dim, J, res)] = 1
    for c in range(ncells(dim, res)):
        if mark[c] != 0 and ctype[c] == LIQUID:
            I = unlin(dim, c, res)
            deep = True
            for o in ti.static(ti.grouped(ti.ndrange(*([(-1, 2)] * dim)))):
                J = I + o
                if inside(dim, J, res):
                    if ctype[lin(dim, J, res)] != LIQUID:
                        deep = False
            if deep:
                rho[c] = 1.0


@ti.kernel
def _merge(x: ti.types.ndarray(), v: ti.types.ndarray(), m: ti.types.ndarray(), lvl: ti.types.ndarray(),
           fl: ti.types.ndarray(), af: ti.types.ndarray(), n: ti.i32, nn: ti.types.ndarray()) -> ti.i32:
    """Alg. 2's merge of each mutual-nearest pair into its lower index (one thread per pair)."""
    k = 0
    for i in range(n):
        j = nn[i]
        if j > i:
            if nn[j] == i:
                mi, mj = m[i], m[j]
                mt = mi + mj
                x[i] = (mi * x[i] + mj * x[j]) / mt
                v[i] = (mi * v[i] + mj * v[j]) / mt
                af[i] = (mi * af[i] + mj * af[j]) / mt  # APIC's affine velocity (transfer = apic)
                m[i] = mt
                lvl[i] = lvl[i] + lvl[j]
                m[j] = 0.0
                lvl[j] = 0
                fl[j] = fl[j] | DEAD
                k += 1
    return k


@ti.kernel
def _split_count(dim: ti.template(), x: ti.types.ndarray(), lvl: ti.types.ndarray(), n: ti.i32,
                 depth: ti.types.ndarray(), res: ivec3, dx: ti.f32, split_depth: ti.i32,
                 cnt: ti.types.ndarray()):
    """Children beyond the first (ℓ − 1) of each merged particle that left the deep zone."""
    for i in range(n):
        c = 0
        if lvl[i] > 1:
            if depth[lin(dim, cell_of(dim, x[i], dx, res), res)] <= split_depth:
                c = lvl[i] - 1
        cnt[i] = c
    cnt[n] = 0


@ti.func
def _offset(dim: ti.template(), seed, i, k, step):
    """A reproducible point in the unit ball (rejection from the cube, 8 tries, then pulled in)."""
    q = ti.Vector([0.0] * dim)
    done = False
    for t in range(8):
        if not done:
            for a in ti.static(range(dim)):
                q[a] = 2.0 * hash01(seed + 7919 * a, i * 64 + k, step * 8 + t) - 1.0
            if q.norm_sqr() <= 1.0:
                done = True
    if not done:
        q = q / ti.max(q.norm(), 1.0)
    return q


@ti.kernel
def _split(dim: ti.template(), x: ti.types.ndarray(), v: ti.types.ndarray(), m: ti.types.ndarray(),
           lvl: ti.types.ndarray(), fl: ti.types.ndarray(), st: ti.types.ndarray(), ax: ti.types.ndarray(),
           af: ti.types.ndarray(), n: ti.i32, cnt: ti.types.ndarray(), off: ti.types.ndarray(), d0: ti.f32,
           L: ti.types.vector(3, ti.f32), seed: ti.i32, step: ti.i32) -> ti.i32:
    """Alg. 2's split: child 0 takes the parent's slot, the others go to n + off[i] + k − 1."""
    k_all = 0
    for i in range(n):
        if cnt[i] > 0:
            ell = lvl[i]
            r = d0 * ti.pow(ti.cast(ell, ti.f32), 1.0 / dim)
            mean = ti.Vector([0.0] * dim)
            for k in range(ell):
                mean += _offset(dim, seed, i, k, step)
            mean /= ti.cast(ell, ti.f32)
            xi, vi, mi = x[i], v[i], m[i]
            mc = mi / ti.cast(ell, ti.f32)
            f = fl[i] & ~(INSERTED | TRANSIENT)
            for k in range(ell):
                q = xi + r * (_offset(dim, seed, i, k, step) - mean)
                for a in ti.static(range(dim)):
                    q[a] = ti.min(ti.max(q[a], 1e-3 * d0), L[a] - 1e-3 * d0)
                s = i if k == 0 else n + off[i] + k - 1
                x[s] = q
                v[s] = vi
                m[s] = mc if k < ell - 1 else mi - mc * ti.cast(ell - 1, ti.f32)
                lvl[s] = 1
                fl[s] = f
                st[s] = ti.Vector([1.0] * dim)
                ax[s] = ti.Matrix.identity(ti.f32, dim)
                af[s] = af[i]  # the children inherit the parent's affine velocity
            k_all += 1
    return k_all


@ti.kernel
def _level_counts(lvl: ti.types.ndarray(), m: ti.types.ndarray(), n: ti.i32, out: ti.types.ndarray()):
    for k in out:
        out[k] = 0
    for i in range(n):
        if m[i] > 0.0:
            ti.atomic_add(out[ti.min(ti.max(lvl[i], 0), out.shape[0] - 1)], 1)


class Adaptive:
    """Alg. 2 on the cell-sorted particles; `resample` returns (merged pairs, split particles)."""

    def __init__(self, grid, params, seed: int = 0):
        self.grid, self.prm, self.seed = grid, params, int(seed)
        self.dim = grid.dim
        self.lmax = level_max(self.dim, params.level_max)
        self.d0 = 0.5 * grid.dx
        self.depth = ti.ndarray(ti.i32, grid.nc)  # cells to the nearest non-liquid cell (capped at merge_depth)
        self.mark = ti.ndarray(ti.i32, grid.nc)   # a merged particle's density kernel reaches the cell
        self.cap = 0
        self.steps = 0
        self.counts = ti.ndarray(ti.i32, self.lmax + 2)
        self.last = dict(n_merged=0, n_split=0)

    def _ensure(self, cap):
        if cap + 2 > self.cap:
            self.cap = cap + 2
            self.nn = ti.ndarray(ti.i32, self.cap)     # merge partner, then children per particle
            self.off = ti.ndarray(ti.i32, self.cap)    # exclusive scan of the children
            self.bsum = ti.ndarray(ti.i32, self.cap // 1024 + 2)

    def zones(self) -> None:
        """`depth` from the grid's last classification (Eq. 15)."""
        g, prm = self.grid, self.prm
        _depth_init(g.ctype, self.depth)
        for k in range(1, prm.merge_depth):
            _depth_pass(self.dim, self.depth, g.res3, k)

    def resample(self, p, cells) -> tuple[int, int]:
        """One merge round and every due split (particles must be in `cells`' order)."""
        prm, g = self.prm, self.grid
        self.steps += 1
        if p.n == 0 or (self.steps - 1) % prm.interval:
            self.last = dict(n_merged=0, n_split=0)
            return 0, 0
        cells.require_fresh(p, "adaptive sampling (Alg. 2)")
        self._ensure(p.capacity)
        self.zones()
        n = p.n
        _nearest(self.dim, p.x, p.m, p.level, p.flags, n, cells.start, self.depth, g.res3, g.dx,
                 prm.merge_depth, self.lmax, self.steps, self.nn)
        merged = _merge(p.x, p.v, p.m, p.level, p.flags, p.c, n, self.nn)
        _split_count(self.dim, p.x, p.level, n, self.depth, g.res3, g.dx, prm.split_depth, self.nn)
        _exclusive_scan(self.nn, self.off, self.bsum, n + 1)
        extra = int(self.off[n])
        split = 0
        if extra:
            p.reserve(n + extra)
            self._ensure(p.capacity)
            L = [float(s) for s in g.size] + [0.0] * (3 - self.dim)
            split = _split(self.dim, p.x, p.v, p.m, p.level, p.flags, p.stretch, p.axes, p.c, n, self.nn, self.off,
                           self.d0, ti.Vector(L), self.seed, self.steps)
            p.n = n + extra
        self.last = dict(n_merged=int(merged), n_split=int(split))
        if merged or split:
            cells.stale("adaptive sampling (merged pairs move to their centre, children within r)")
        return int(merged), int(split)

    def fill_deep(self, p) -> None:
        """After the classification (Eq. 15): the merged particles' deep cells read ρ = 1."""
        g = self.grid
        _fill_deep(self.dim, p.x, p.level, p.n, g.ctype, g.rho, self.mark, g.res3, g.dx)

    def level_counts(self, p) -> dict:
        """Live particles per level {ℓ: count}."""
        if p.n == 0:
            return {}
        _level_counts(p.level, p.m, p.n, self.counts)
        c = self.counts.to_numpy()
        return {int(k): int(c[k]) for k in np.nonzero(c)[0]}


def unit_points(x: np.ndarray, level: np.ndarray, d0: float, dim: int) -> np.ndarray:
    """Positions with every merged particle spread back into ℓ points within its radius (on a
    regular pattern: the surface mesher and the renderer expect the unit spacing d0)."""
    level = np.asarray(level)
    big = level > 1
    if not big.any():
        return x
    out = [x[~big]]
    for ell in np.unique(level[big]):
        pts = x[level == ell]
        k = int(np.ceil(ell ** (1.0 / dim) - 1e-9))
        g = (np.arange(k) - 0.5 * (k - 1)) * d0
        offs = np.stack(np.meshgrid(*([g] * dim), indexing="ij"), -1).reshape(-1, dim)[:ell]
        offs = offs - offs.mean(0)
        out.append((pts[:, None, :] + offs[None]).reshape(-1, dim))
    return np.concatenate(out)
