"""Surface tension as a pressure jump at the free surface (SPEC §10; Kang, Fedkiw & Liu 2000).

The ghost-fluid pressure solve already places the interface between a liquid and an air cell at
θ = φ_l/(φ_l − φ_a) of the way; with tension the liquid's pressure there is σκ instead of 0, so the
jump enters as a known Dirichlet value (pressure.py). κ from height functions where the surface
allows them (_heights: second order), else ∇·n of the density level set ρ (the quadratic B-spline
density of the particles, smooth over three cells): n from the depth below the surface that ρ reads
(a distance near the surface), κ by central differences at cell centres. Averaged over the surface
against particle noise; the pressure solve takes κ of the cell nearer the surface of each pair.
Clamped to ±(d − 1)/Δx (a drop two cells across) so that lone particles stay stable.

Explicit in time: the capillary waves of the shortest resolved length need dt ≤ √(ρΔx³/(2πσ))
(Brackbill, Kothe & Zemach 1992), which joins `Simulation.dt_limit`.
"""
import math

import numpy as np
import taichi as ti

from .funcs import depth, ivec3, lin, ncells, unit, unlin


@ti.kernel
def _depths(dim: ti.template(), rho: ti.types.ndarray(), res: ivec3, dep: ti.types.ndarray()):
    """The depth below the surface (cells) that each cell's ρ reads, once (funcs.depth)."""
    for c in range(ncells(dim, res)):
        dep[c] = depth(rho[c])


@ti.func
def _stencil(dim: ti.template(), I, a: ti.template(), res):
    """The two cells of a central difference along a at I, over two cells. At a domain wall the cell
    outside is the mirror image of the cell itself: the walls are free-slip, the liquid meets them at
    a right angle (neutral wetting), so the level set is even across the wall and the a-component of
    its normal odd. Returns the cells and the signs (−1 for a mirror) of their normals' a-component."""
    e = unit(dim, a)
    lo = I - e
    hi = I + e
    slo = 1.0
    shi = 1.0
    if lo[a] < 0:
        lo = I
        slo = -1.0
    if hi[a] >= res[a]:
        hi = I
        shi = -1.0
    return lin(dim, lo, res), lin(dim, hi, res), slo, shi


@ti.kernel
def _normals(dim: ti.template(), dep: ti.types.ndarray(), res: ivec3, dx: ti.f32, nrm: ti.types.ndarray()):
    """Outward unit normal at cell centres from the depth below the surface that ρ reads (funcs.depth,
    a distance in cells near the surface, where ρ's own profile is curved and would bend the
    differenced normal): n = −∇d/|∇d| by central differences (mirrored at the walls); 0 where ρ is flat."""
    for c in range(ncells(dim, res)):
        n = ti.Vector([0.0] * dim)
        I = unlin(dim, c, res)
        gv = ti.Vector([0.0] * dim)
        for a in ti.static(range(dim)):
            lo, hi, _, _ = _stencil(dim, I, a, res)
            gv[a] = 0.5 * (dep[hi] - dep[lo])
        mag = gv.norm()
        if mag > 1e-3:
            n = -gv / mag
        nrm[c] = n


@ti.kernel
def _curvature(dim: ti.template(), nrm: ti.types.ndarray(), dep: ti.types.ndarray(), res: ivec3, dx: ti.f32,
               kmax: ti.f32, kappa: ti.types.ndarray()) -> ti.f32:
    """κ = ∇·n at cell centres, clamped to ±kmax; returns max |κ|."""
    out = 0.0
    for c in range(ncells(dim, res)):
        k = 0.0
        if ti.abs(dep[c]) < 1.5:
            I = unlin(dim, c, res)
            n = nrm[c]
            for a in ti.static(range(dim)):
                lo, hi, slo, shi = _stencil(dim, I, a, res)
                # a neighbour behind this cell's face whose normal faces away from it lies across the
                # medial axis of a body under ~3 cells thick (a sheet's other face): differencing across
                # it read the flip of n as κ ≈ 1/Δx all along a flat sheet (so the sheet's pressure was
                # uniform and its free end did not retract); difference one-sided towards this cell's own
                # face instead. Across an AIR gap (a notch closing, a rope laid onto its pile) the normals
                # face each other and the difference stays central: the notch's strong negative κ is
                # real. Not in cells over a cell deep, whose normals are the bulk's noise in ρ (and
                # whose κ neither the filter nor the solve reads)
                mhi = nrm[hi]
                mlo = nrm[lo]
                mhi[a] *= shi   # a mirror image's normal (_stencil)
                mlo[a] *= slo
                nhi = mhi[a]
                nlo = mlo[a]
                span = 2.0
                if mhi.dot(n) < 0.0 and dep[c] < 1.0 and n[a] < 0.0 and nhi > 0.0:
                    nhi = n[a]
                    span -= 1.0
                if mlo.dot(n) < 0.0 and dep[c] < 1.0 and n[a] > 0.0 and nlo < 0.0:
                    nlo = n[a]
                    span -= 1.0
                if span > 0.0:
                    k += (nhi - nlo) / (span * dx)
        # the level set through this cell lies d cells inside the surface: carry its curvature out to
        # the surface (a sphere's level sets: κ_Γ = κ/(1 + κ·d·Δx/(d_dim − 1))), so that a cell half a
        # cell inside does not read 1/(R − Δx/2) (first order) and every cell estimates the same κ_Γ
        den = 1.0 + k * dep[c] * dx / (dim - 1)
        if den > 0.25:
            k /= den
        k = ti.min(ti.max(k, -kmax), kmax)
        kappa[c] = k
        ti.atomic_max(out, ti.abs(k))
    return out


HALF = 5   # a height column spans 2·HALF + 1 cells along the normal's axis
WIDE = 2   # the fit takes (2·WIDE + 1)^(d−1) columns across it


@ti.func
def _column(dim: ti.template(), rho: ti.template(), I, a: ti.template(), s, res):
    """Liquid in the column of 2·HALF + 1 cells along a through I (cells), and whether it is a
    height: a crossing of ρ = ½, liquid (ρ ≥ ½) on the side −s (s the sign of the normal's
    a-component) at least two cells deep, air (ρ < ½) at least two cells out. The sum of ρ over the cells
    within 1.5 cells of the surface is exact for any particle layout (a particle's B-spline weights
    sum to one along the column: Σ_j CDF(z − j) = z + const) and linear in the particles' positions;
    the cells deeper than that count 1, which keeps the bulk's noise in ρ out. A column may leave the
    domain (_along): the surface within HALF cells of a wall then keeps its heights, where cut off it
    fell back to the level set's κ, a few % off the heights' on the rest of the same drop, and that
    one-sided difference pulled a drop 4 cells from a wall towards it (1.5 mm in 0.24 s: 5 mm drop, 8
    cells across, Oh = 10)."""
    h = 0.0
    q = -1               # the last cell (from the liquid end, m = 0..2·HALF) of the first run with ρ ≥ ½
    r = 2 * HALF + 1     # the first cell with ρ ≥ ½ again beyond it (another body)
    stride = 1
    for b in ti.static(range(a)):
        stride *= res[b]
    base = lin(dim, I, res) - I[a] * stride   # the column's cell j along a is base + j·stride
    for m in range(2 * HALF + 1):  # runtime loops: unrolled, the 3D stencil took minutes to compile
        if _along(rho, base, stride, I[a] + s * (m - HALF), res[a], q == m - 1) >= 0.5:
            if q == m - 1:
                q = m
            else:
                r = m
                break
        elif q == -1:
            break  # air at the liquid end: not a height (a film within HALF of a floor reads its image's air)
    ok = q >= 2 and q <= 2 * HALF - 2 and r >= q + 3
    # liquid beyond the air gap ends the column halfway across the gap, at the mirror plane between two bodies
    end = 2 * HALF if r > 2 * HALF else (q + r) // 2
    if ok:
        for m in range(end + 1):
            h += 1.0 if m < q - 1 else ti.min(_along(rho, base, stride, I[a] + s * (m - HALF), res[a], m <= q), 1.0)
    return h, ok


@ti.func
def _along(rho: ti.template(), base, stride, j, n, liquid_side):
    """ρ of the column's cell j (of n along its axis; flat index base + j·stride). Beyond a wall: on the
    liquid's side of the column's crossing the mirror image (the free-slip wall is a mirror plane, as in
    _stencil: liquid lying on a floor continues below it), on the air's side none (ρ = 0): the real
    cells' ρ holds this body's tails but not its image's, and reading them twice (mirrored) bent the
    heights of a drop 3 cells from a wall."""
    v = 0.0
    k = j
    if (k >= 0 and k < n) or liquid_side:
        if k < 0:
            k = -1 - k
        if k >= n:
            k = 2 * n - 1 - k
        v = rho[base + ti.min(ti.max(k, 0), n - 1) * stride]
    return v


@ti.func
def _mirror(dim: ti.template(), J, res):
    """J folded back into the domain across its walls (the free-slip walls are mirror planes, as in
    _stencil)."""
    for b in ti.static(range(dim)):
        if J[b] < 0:
            J[b] = -1 - J[b]
        if J[b] >= res[b]:
            J[b] = 2 * res[b] - 1 - J[b]
        J[b] = ti.min(ti.max(J[b], 0), res[b] - 1)  # a grid thinner than the stencil: fold once, then clamp
    return J


@ti.kernel
def _heights(dim: ti.template(), rho: ti.types.ndarray(), dep: ti.types.ndarray(), nrm: ti.types.ndarray(),
             res: ivec3, dx: ti.f32, kmax: ti.f32, kappa: ti.types.ndarray(), took: ti.types.ndarray()) -> ti.i32:
    """κ from height functions (Cummins, Francois & Kothe 2005; Popinet 2009) where they exist: the
    columns of liquid along the normal's largest axis through the cell and its neighbours across it
    (_column), a least-squares quadric h = a + b·t + c·t² (+ the cross term in 3D) fitted to the
    (2·WIDE + 1)^(d−1) column heights, κ = −h''/(1 + h'²)^{3/2} (2D; the mean-curvature form in 3D).
    Second order in Δx where the level set's ∇·n is first order (its normals are differenced twice);
    the fit over five columns rather than the usual three differences out the half-cell staircase of
    seeded particles (the three-point second difference of a lattice drop read κ ± 70 %). Cells
    whose columns are not heights (thin sheets, a wall in the way, a surface turning within the
    stencil) keep the level set's κ already in `kappa`. `took` is 1 where a height κ was written, else 0.
    Returns how many cells took a height κ."""
    count = 0
    for c in range(ncells(dim, res)):
        took[c] = 0
        if ti.abs(dep[c]) < 1.5:
            n = nrm[c]
            I = unlin(dim, c, res)
            big = 0
            for a in ti.static(range(1, dim)):
                if ti.abs(n[a]) > ti.abs(n[big]):
                    big = a
            for a in ti.static(range(dim)):
                if big == a and ti.abs(n[a]) > 0.0:
                    s = 1 if n[a] > 0.0 else -1
                    ok = True
                    if ti.static(dim == 2):
                        b = 1 - a
                        h1 = 0.0  # Σ t·H / Σ t²
                        h2 = 0.0  # Σ (t² − 2)·H / Σ (t² − 2)²  (= h''/2)
                        for t in range(-WIDE, WIDE + 1):
                            J = I
                            J[b] += t
                            h, good = _column(dim, rho, _mirror(dim, J, res), a, s, res)
                            ok = ok and good
                            h1 += t * h / 10.0
                            h2 += (t * t - 2) * h / 14.0
                        if ok:
                            kappa[c] = ti.min(ti.max(-2.0 * h2 / (ti.pow(1.0 + h1 * h1, 1.5) * dx), -kmax), kmax)
                            took[c] = 1
                            count += 1
                    else:
                        b = (a + 1) % 3
                        e = (a + 2) % 3
                        hx = 0.0
                        hy = 0.0
                        cxx = 0.0
                        cyy = 0.0
                        hxy = 0.0
                        for t, r in ti.ndrange((-WIDE, WIDE + 1), (-WIDE, WIDE + 1)):
                            J = I
                            J[b] += t
                            J[e] += r
                            h, good = _column(dim, rho, _mirror(dim, J, res), a, s, res)
                            ok = ok and good
                            hx += t * h / 50.0
                            hy += r * h / 50.0
                            cxx += (t * t - 2) * h / 70.0
                            cyy += (r * r - 2) * h / 70.0
                            hxy += t * r * h / 100.0
                        if ok:
                            hxx = 2.0 * cxx
                            hyy = 2.0 * cyy
                            k = -(hxx * (1.0 + hy * hy) + hyy * (1.0 + hx * hx) - 2.0 * hxy * hx * hy) / (
                                ti.pow(1.0 + hx * hx + hy * hy, 1.5) * dx)
                            kappa[c] = ti.min(ti.max(k, -kmax), kmax)
                            took[c] = 1
                            count += 1
    return count


@ti.kernel
def _smooth(dim: ti.template(), raw: ti.types.ndarray(), dep: ti.types.ndarray(), res: ivec3,
            kappa: ti.types.ndarray()) -> ti.f32:
    """κ averaged over the 3^d block around each cell, each cell weighted by how near the surface it
    lies (1 − |depth|, 0 beyond a cell): the particles' noise in ρ bends single cells' normals, and
    the jump must not follow it (it drives spurious currents). At a domain wall the block folds back
    (_mirror), as _stencil and the heights do: until session 23 it dropped the cells beyond, so a wall
    cell's average was one-sided and the filters' zeros (3-cell waves, the checkerboard) did not hold
    there: with DISPERSION a capillary wave at 32 cells per wavelength grew 3-cell waves at its walls
    (RMS/a0 0.163; folded 0.034, and 0.005 with the position correction's wall rule too). Returns max |κ|."""
    out = 0.0
    for c in range(ncells(dim, res)):
        k = 0.0
        if ti.abs(dep[c]) < 1.5:  # the pressure solve reads κ within a cell of the surface only
            I = unlin(dim, c, res)
            sw = 0.0
            sk = 0.0
            for o in ti.static(ti.grouped(ti.ndrange(*([3] * dim)))):
                j = lin(dim, _mirror(dim, I + o - 1, res), res)
                wgt = ti.max(0.0, 1.0 - ti.abs(dep[j]))
                sw += wgt
                sk += wgt * raw[j]
            k = raw[c]
            if sw > 0.0:
                k = sk / sw
        kappa[c] = k
        ti.atomic_max(out, ti.abs(k))
    return out


# (11A + 26A² − 21A³)/16 of the box average A (eigenvalue a = (1 + 2cos θ)/3 along the surface): f(1) = 1 and
# f'(1) = 0, so long waves (a drop's mode 2 at 16 cells per diameter: a = 0.98) keep their curvature to 1e-3,
# where A² loses 4 % of it (its period runs 2 % longer per pass); f = 0 at a = 0 (3-cell waves) and a = −⅓
# (the 2-cell checkerboard of particle noise). Measured at 16 cells per diameter: mode-2 period 2D 5.8 → 3.4 %,
# 3D 6.9 → 2.6 % long; static drop's spurious currents 3D 2 → 4.9 % of √(σ/ρR) (one box pass: 9.4 %)
FLAT = (11.0 / 16.0, 26.0 / 16.0, -21.0 / 16.0)
# The same zeros, with f'(1) = −1.72 instead of 0, for κ from heights: their five-column quadric fit reads a wave
# of θ radians per cell at 1 − 0.37θ² and the B-spline ρ it sums at sinc³(θ/2) ≈ 1 − θ²/8 (0.926 of the exact
# κ at 16 cells per wavelength, 0.981 at 32; measured 0.925 / 0.980 on the capillary wave's first step), i.e. at
# 1 − 1.48(1 − a) + O((1 − a)²); f = (67a + 149a² − 156a³)/60 = a(a + ⅓)(67/20 − 13a/5) lifts it back: heights × f is within
# 0.6 % of 1 from 16 to 64 cells per wavelength (0.97 at 12, 0.84 at 8; f peaks at 1.15 near a = 0.8, where the
# heights read 0.72)
SHARP = (67.0 / 60.0, 149.0 / 60.0, -156.0 / 60.0)
# SHARP makes κ right; DISPERSION makes the capillary wave's frequency right (a dispersion-relation-preserving
# filter, in the sense of Tam & Webb 1993). Even with the exact κ, the discrete step turns a cosine surface's
# jump into less acceleration than σk³/ρ: the ghost-fluid projection's Dirichlet-to-Neumann map reads
# 2·tanh(k'Δx/2)/Δx ≈ k(1 − θ²/6) of the liquid's pressure mode, and G2P and the advection interpolate it
# multilinearly (sinc²(θ/2) ≈ 1 − θ²/12). Measured as the first substep's ω²/(σk³/ρ) of a cosine surface with
# the exact κ (`validation.capillary_dispersion`, 12–48 cells per wavelength): 1 − 0.209θ², 0.965 at 16 cells
# per wavelength, and with SHARP's κ the whole chain 0.959 (the wave's ω 2 % low, which is what its long
# run read). The cubic with SHARP's zeros fitted (minimax over 16–64 cells per wavelength) to
# 1/(heights' response × that loss): f = (16a + 35a² − 39a³)/12 = a(a + ⅓)(4 − 13a/4); predicted within
# 0.5 % of 1 from 16 to 64 cells (0.96 at 12, 0.79 at 8), measured 0.963 / 0.9945 / 1.005 / 1.002 at 12 /
# 16 / 24 / 32; f peaks at 1.27 near a = 0.78. Only where κ came from heights: a surface with liquid
# under it, the case that loss was measured on. Elsewhere (thin sheets, a wall in the way) SHARP: with
# DISPERSION there too, a sheet one cell thick retracted at 0.67 of Taylor–Culick's speed instead of 0.75.
# Fitted to a flat surface: small drops lose less and are over-lifted (2D mode 2 at 8 cells per diameter
# 8.8 % short, SHARP 3.8 %; at 16 and 32 0.05 and 0.4 % long, SHARP 1.3 and 1.1 %).
DISPERSION = (16.0 / 12.0, 35.0 / 12.0, -39.0 / 12.0)


@ti.kernel
def _flat(a1: ti.types.ndarray(), a2: ti.types.ndarray(), nc: ti.i32, f1: ti.f32, f2: ti.f32, f3: ti.f32,
          g1: ti.f32, g2: ti.f32, g3: ti.f32, took: ti.types.ndarray(), kappa: ti.types.ndarray()) -> ti.f32:
    """κ = (f1, f2, f3) · (Aκ, A²κ, A³κ) (FLAT, SHARP), or (g1, g2, g3) where `took` marks a height κ
    (DISPERSION); A³κ arrives in `kappa`. Returns max |κ|."""
    out = 0.0
    for c in range(nc):
        k = f1 * a1[c] + f2 * a2[c] + f3 * kappa[c]
        if took[c] != 0:
            k = g1 * a1[c] + g2 * a2[c] + g3 * kappa[c]
        kappa[c] = k
        ti.atomic_max(out, ti.abs(k))
    return out


def capillary_dt(density: float, sigma: float, dx: float, viscosity: float = 0.0, cfl: float = 1.0,
                 viscous_cfl: float = 0.0) -> float:
    """The explicit jump's time-step limit: cfl·√(ρΔx³/(2πσ)) (Brackbill et al. 1992: the shortest capillary
    wave's period), or, where the viscous solve runs and it is larger, viscous_cfl·μΔx/σ: a grid-scale wave
    with μ/√(ρσΔx) ≫ 1 does not oscillate but relaxes at ~σ/(μΔx), and the implicit viscous step keeps the
    explicit jump stable below a multiple of that time (Galusinski & Vigneaux 2008). inf without tension."""
    if not sigma > 0:
        return math.inf
    return max(cfl * math.sqrt(density * dx ** 3 / (2 * math.pi * sigma)), viscous_cfl * viscosity * dx / sigma)


def bond_number(density: float, sigma: float, g: float, dx: float) -> float:
    """Grid Bond number ρgΔx²/σ: gravity against tension at the scale of one cell."""
    return density * g * dx * dx / sigma if sigma > 0 else math.inf


def needed(params, density: float, sigma: float, g: float, dx: float) -> tuple[bool, str]:
    """Whether the tension stage runs, and why (SPEC §10: model only what a scene needs).

    Tension shapes what the grid resolves when the capillary length √(σ/(ρg)) is at least a cell,
    i.e. the grid Bond number ρgΔx²/σ ≤ `auto_bond` (1): drops, rims and fingers of a crown at
    0.5 mm cells yes (0.03), a 15 cm dam break at 11 mm cells no (17)."""
    bo = bond_number(density, sigma, g, dx)
    if params.enabled == "true":
        return sigma > 0, f"surface_tension.enabled=true (ρgΔx²/σ = {bo:.3g})"
    if params.enabled == "false":
        return False, f"surface_tension.enabled=false (ρgΔx²/σ = {bo:.3g})"
    on = sigma > 0 and bo <= params.auto_bond
    return on, (f"auto: ρgΔx²/σ = {density:g} kg/m³ × {g:g} m/s² × ({dx:.3g} m)² / {sigma:g} N/m = {bo:.3g} "
                f"{'≤' if on else '>'} {params.auto_bond:g}")


class SurfaceTension:
    """Curvature of the liquid's level set and the jump coefficient for the pressure solve."""

    def __init__(self, grid, params, density: float, sigma: float, viscosity: float = 0.0):
        """`viscosity`: μ (Pa·s) where the viscous solve runs, else 0."""
        self.grid, self.params = grid, params
        self.density, self.sigma = float(density), float(sigma)
        self.viscosity = float(viscosity)
        self.grid_ohnesorge = float(viscosity) / math.sqrt(self.density * self.sigma * grid.dx)
        self.passes = params.smoothing if self.grid_ohnesorge < params.smoothing_max_oh else 0
        self.nrm = ti.Vector.ndarray(grid.dim, ti.f32, grid.nc)  # outward normal at cell centres
        self.raw = ti.ndarray(ti.f32, grid.nc)                    # ∇·n before smoothing (1/m)
        self.dep = ti.ndarray(ti.f32, grid.nc)                    # depth below the surface ρ reads (cells)
        self.kmax = (grid.dim - 1) / grid.dx * params.max_curvature  # clamp of |κ| (1/m)
        self.flat = self.passes > 0 and params.smoothing_filter != "box"
        # the heights' long-wave loss is known and SHARP undoes it; the level set's is first order. In 3D
        # SHARP's lift of the 4–8-cell band doubles a static drop's spurious currents (16 cells across:
        # 4.4 → 8.2 % of √(σ/ρR), over the 5 %), so `auto` keeps FLAT there (mode-2 period 2.6 % long);
        # in 2D it takes DISPERSION at height cells (the 2D wave is where the step's loss was measured)
        wave = params.smoothing_filter == "dispersion" or (params.smoothing_filter == "auto" and grid.dim == 2
                                                            and params.curvature == "heights")
        sharp = wave or params.smoothing_filter == "sharp"
        self.filter = SHARP if sharp else FLAT
        self.filter_heights = DISPERSION if wave else self.filter  # the cells whose κ came from heights
        self.took = ti.ndarray(ti.i32, grid.nc)                    # 1: that cell's κ came from heights
        self.took.fill(0)
        if self.flat:
            self.a1 = ti.ndarray(ti.f32, grid.nc)  # Aκ, A²κ (1/m)
            self.a2 = ti.ndarray(ti.f32, grid.nc)
        self.last = dict(max_curvature=0.0)

    def dt_limit(self) -> float:
        return capillary_dt(self.density, self.sigma, self.grid.dx, self.viscosity, self.params.cfl,
                            self.params.viscous_cfl)

    def apply(self, pressure, dt: float) -> None:
        """Fill the pressure solver's κ and jump for this substep (after P2G has made ρ)."""
        g = self.grid
        _depths(g.dim, g.rho, g.res3, self.dep)
        _normals(g.dim, self.dep, g.res3, g.dx, self.nrm)
        _curvature(g.dim, self.nrm, self.dep, g.res3, g.dx, self.kmax, self.raw)
        nh = 0
        if self.params.curvature == "heights":
            nh = int(_heights(g.dim, g.rho, self.dep, self.nrm, g.res3, g.dx, self.kmax, self.raw, self.took))
        if self.passes == 0:
            pressure.kappa.copy_from(self.raw)
            kabs = float(np.abs(self.raw.to_numpy()).max()) if g.nc else 0.0
        elif self.flat:
            _smooth(g.dim, self.raw, self.dep, g.res3, self.a1)
            _smooth(g.dim, self.a1, self.dep, g.res3, self.a2)
            _smooth(g.dim, self.a2, self.dep, g.res3, pressure.kappa)
            kabs = float(_flat(self.a1, self.a2, g.nc, *self.filter, *self.filter_heights, self.took, pressure.kappa))
        else:
            kabs = float(_smooth(g.dim, self.raw, self.dep, g.res3, pressure.kappa))
            for _ in range(self.passes - 1):
                self.raw.copy_from(pressure.kappa)
                kabs = float(_smooth(g.dim, self.raw, self.dep, g.res3, pressure.kappa))
        pressure.jump = self.sigma * dt / (self.density * g.dx)
        pressure.jump_scale = pressure.jump * kabs
        self.last = dict(max_curvature=kabs, height_cells=nh)
