"""Surface tension as a pressure jump at the free surface (SPEC §10; Kang, Fedkiw & Liu 2000).

The ghost-fluid pressure solve already places the interface between a liquid and an air cell at
θ = φ_l/(φ_l − φ_a) of the way; with tension the liquid's pressure there is σκ instead of 0, so the
jump enters as a known Dirichlet value (pressure.py). κ = ∇·n from the density level set ρ (the
quadratic B-spline density of the particles, smooth over three cells): n from the depth below the
surface that ρ reads (a distance near the surface), κ by central differences at cell centres; the
pressure solve takes κ of the cell nearer the surface of each pair. Clamped to ±(d − 1)/Δx (a drop two cells across) so that lone particles stay stable.

Explicit in time: the capillary waves of the shortest resolved length need dt ≤ √(ρΔx³/(2πσ))
(Brackbill, Kothe & Zemach 1992), which joins `Simulation.dt_limit`.
"""
import math

import taichi as ti

from .funcs import depth, ivec3, lin, ncells, unit, unlin


@ti.kernel
def _depths(dim: ti.template(), rho: ti.types.ndarray(), res: ivec3, dep: ti.types.ndarray()):
    """The depth below the surface (cells) that each cell's ρ reads, once (funcs.depth)."""
    for c in range(ncells(dim, res)):
        dep[c] = depth(rho[c])


@ti.func
def _stencil(dim: ti.template(), I, a: ti.template(), res):
    """The two cells of a central difference along a at I (one-sided at the walls: the cell itself)
    and their distance in cells (0 on a grid one cell wide)."""
    e = unit(dim, a)
    lo = I - e
    hi = I + e
    h = 2.0
    if lo[a] < 0:
        lo = I
        h = 1.0
    if hi[a] >= res[a]:
        hi = I
        h -= 1.0
    return lin(dim, lo, res), lin(dim, hi, res), h


@ti.kernel
def _normals(dim: ti.template(), dep: ti.types.ndarray(), res: ivec3, dx: ti.f32, nrm: ti.types.ndarray()):
    """Outward unit normal at cell centres from the depth below the surface that ρ reads (funcs.depth,
    a distance in cells near the surface, where ρ's own profile is curved and would bend the
    differenced normal): n = −∇d/|∇d| by central differences (one-sided at the walls); 0 where ρ is flat."""
    for c in range(ncells(dim, res)):
        n = ti.Vector([0.0] * dim)
        I = unlin(dim, c, res)
        gv = ti.Vector([0.0] * dim)
        for a in ti.static(range(dim)):
            lo, hi, h = _stencil(dim, I, a, res)
            if h > 0.0:
                gv[a] = (dep[hi] - dep[lo]) / h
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
            for a in ti.static(range(dim)):
                lo, hi, h = _stencil(dim, I, a, res)
                if h > 0.0:
                    k += (nrm[hi][a] - nrm[lo][a]) / (h * dx)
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


@ti.kernel
def _smooth(dim: ti.template(), raw: ti.types.ndarray(), dep: ti.types.ndarray(), res: ivec3,
            kappa: ti.types.ndarray()) -> ti.f32:
    """κ averaged over the 3^d block around each cell, each cell weighted by how near the surface it
    lies (1 − |depth|, 0 beyond a cell): the particles' noise in ρ bends single cells' normals, and
    the jump must not follow it (it drives spurious currents). Returns max |κ|."""
    out = 0.0
    for c in range(ncells(dim, res)):
        k = 0.0
        if ti.abs(dep[c]) < 1.5:  # the pressure solve reads κ within a cell of the surface only
            I = unlin(dim, c, res)
            sw = 0.0
            sk = 0.0
            for o in ti.static(ti.grouped(ti.ndrange(*([3] * dim)))):
                J = I + o - 1
                ok = True
                for a in ti.static(range(dim)):
                    if J[a] < 0 or J[a] >= res[a]:
                        ok = False
                if ok:
                    j = lin(dim, J, res)
                    wgt = ti.max(0.0, 1.0 - ti.abs(dep[j]))
                    sw += wgt
                    sk += wgt * raw[j]
            k = raw[c]
            if sw > 0.0:
                k = sk / sw
        kappa[c] = k
        ti.atomic_max(out, ti.abs(k))
    return out


def capillary_dt(density: float, sigma: float, dx: float) -> float:
    """Brackbill et al. 1992: dt ≤ √(ρΔx³/(2πσ)) (inf without tension)."""
    return math.sqrt(density * dx ** 3 / (2 * math.pi * sigma)) if sigma > 0 else math.inf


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

    def __init__(self, grid, params, density: float, sigma: float):
        self.grid, self.params = grid, params
        self.density, self.sigma = float(density), float(sigma)
        self.nrm = ti.Vector.ndarray(grid.dim, ti.f32, grid.nc)  # outward normal at cell centres
        self.raw = ti.ndarray(ti.f32, grid.nc)                    # ∇·n before smoothing (1/m)
        self.dep = ti.ndarray(ti.f32, grid.nc)                    # depth below the surface ρ reads (cells)
        self.kmax = (grid.dim - 1) / grid.dx * params.max_curvature  # clamp of |κ| (1/m)
        self.last = dict(max_curvature=0.0)

    def dt_limit(self) -> float:
        return self.params.cfl * capillary_dt(self.density, self.sigma, self.grid.dx)

    def apply(self, pressure, dt: float) -> None:
        """Fill the pressure solver's κ and jump for this substep (after P2G has made ρ)."""
        g = self.grid
        _depths(g.dim, g.rho, g.res3, self.dep)
        _normals(g.dim, self.dep, g.res3, g.dx, self.nrm)
        _curvature(g.dim, self.nrm, self.dep, g.res3, g.dx, self.kmax, self.raw)
        kabs = float(_smooth(g.dim, self.raw, self.dep, g.res3, pressure.kappa))
        for _ in range(self.params.smoothing - 1):
            self.raw.copy_from(pressure.kappa)
            kabs = float(_smooth(g.dim, self.raw, self.dep, g.res3, pressure.kappa))
        pressure.jump = self.sigma * dt / (self.density * g.dx)
        pressure.jump_scale = pressure.jump * kabs
        self.last = dict(max_curvature=kabs)
