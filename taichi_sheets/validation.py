"""Validation cases against references no one here wrote (`taichi_sheets/reference/`)."""
from __future__ import annotations

import math
import time

import numpy as np

from . import reference
from .config import SolverParams


def load_csv(name: str) -> dict[str, np.ndarray]:
    """A reference table shipped in the package (see `taichi_sheets.reference`)."""
    return reference.load(name)


def dam_break_front(cells_per_a: int, T_values=(1.0, 1.5, 2.0, 2.5, 3.0), dim: int = 2, length: float = 5.0,
                    params: SolverParams = SolverParams(), a: float = 0.146, seed: int = 0) -> dict:
    """Run the dam break (column a × 2a, slip walls, dry floor) and return the surge front
    Z = x_front/a at the dimensionless times T = t·√(2g/a). The tank is `length`·a long so the front
    stays clear of the far wall up to T = 3 (Z ≈ 4.1)."""
    from .scenes import load_scene
    from .solver import Simulation
    scene = load_scene("dam-break", dim, {"a": str(a), "length": str(length), "height": "2.2"})
    res = int(round(cells_per_a * length))
    sim = Simulation(scene, params, res=res, seed=seed)
    tscale = math.sqrt(2 * params.gravity / a)
    Z, wall, substeps = [], 0.0, 0
    for T in T_values:
        t0 = time.perf_counter()
        st = sim.step(T / tscale - sim.t)
        wall += time.perf_counter() - t0
        substeps += st["substeps"]
        x = sim.p.numpy()["x"]
        Z.append((float(x[:, 0].max()) + 0.5 * sim.d0) / a)
    return dict(T=list(T_values), Z=Z, wall_s=wall, sim_s=sim.t, substeps=substeps, particles=sim.p.n,
                cells=list(sim.cells), cells_per_a=cells_per_a, mass=sim.p.total_mass(), mass0=None,
                volume_change=sim.pressure.volume() / sim.pressure.V0 - 1.0)


def front_errors(result: dict) -> dict:
    """Relative front error against the SPH reference and deviation from Martin & Moyce (1952)."""
    ref = load_csv("dam_break_sph_reference.csv")
    exp = load_csv("dam_break_martin_moyce_1952.csv")
    T, Z = np.array(result["T"]), np.array(result["Z"])
    z_ref = np.interp(T, ref["T"], ref["Z"])
    sel = exp["a_inch"] == 2.25  # the larger column: the longer series
    z_exp = np.interp(T, exp["T"][sel], exp["Z"][sel])
    return dict(err_ref=((Z - z_ref) / z_ref).tolist(), dev_exp=((Z - z_exp) / z_exp).tolist(),
                z_ref=z_ref.tolist(), z_exp=z_exp.tolist())


def free_sheet(res: int = 32, insert: bool = True, correction: bool = True, steps: int = 60, seed: int = 1,
               L: float = 0.32) -> list:
    """A free one-particle-thick disc of liquid (radius 0.03 m), no gravity, stretching radially
    (u = 6 s⁻¹·r: its area grows as (1 + 6t)²) with nothing feeding it, on a res³ grid of a cube L
    wide, particles d0 = Δx/2 apart. Insertion keeps it whole for a while, but it must rupture well
    before its rim reaches the walls (t ≈ 0.72 s). α_L = 0.6 keeps the sheet (half a full cell's mass)
    out of the pressure solve, so it moves ballistically and only insertion and removal act.
    Returns (t, coverage of the disc inside 0.9 of its 90 % radius, particles) every 0.01 s."""
    from .config import CorrectionParams, SheetParams, SurfaceTensionParams
    from .scene import Scene
    from .solver import Simulation
    prm = SolverParams(gravity=0.0, alpha_liquid=0.6, sheets=SheetParams(enabled=insert),
                       correction=CorrectionParams(enabled=correction),
                       surface_tension=SurfaceTensionParams(enabled="false"))
    sim = Simulation(Scene("free-sheet", 3, (L, L, L), liquids=[]), prm, res=res, seed=seed)
    d0 = sim.d0
    c = np.full(3, 0.5 * L)
    m = int(math.ceil(0.06 / d0)) + 2
    ax = (np.arange(m) - (m - 1) / 2) * d0
    a, b = np.meshgrid(ax, ax, indexing="ij")
    x = np.stack([a.ravel(), np.zeros(a.size), b.ravel()], 1) + c
    x = x[np.linalg.norm(x - c, axis=1) < 0.03]
    v = 6.0 * (x - c)
    v[:, 1] = 0.0
    sim.p.add(x, v)
    out = []
    for _ in range(steps):
        sim.step(0.01)
        d = sim.p.numpy()
        rr = np.linalg.norm((d["x"] - c)[:, [0, 2]], axis=1)
        R = np.quantile(rr, 0.9) if len(rr) else 0.0
        out.append((sim.t, sheet_coverage(d["x"], d0, c, 0.0, 0.9 * R), sim.p.n))
    return out


def sheet_coverage(x: np.ndarray, radius: float, centre, r_in: float, r_out: float, axis: int = 1,
                   spacing: float | None = None, band: tuple | None = None) -> float:
    """Sheet integrity: the fraction of an annulus r_in ≤ r ≤ r_out (m) around `centre` in the plane
    normal to `axis` (a fine raster, spacing radius/2) that lies within `radius` of some particle
    projected onto that plane. 1 = an unbroken sheet, 0 = nothing there. In 2D the "annulus" is
    the two segments r_in ≤ |x − c| ≤ r_out along the other axis. With band = (lo, hi), only
    particles with lo ≤ x[axis] ≤ hi count (the sheet, not a puddle below it)."""
    from scipy.spatial import cKDTree
    x = np.asarray(x, float)
    if band is not None:
        x = x[(x[:, axis] >= band[0]) & (x[:, axis] <= band[1])]
    keep = [a for a in range(x.shape[1]) if a != axis]
    c = np.asarray(centre, float)[keep]
    h = spacing or 0.5 * radius
    if len(keep) == 1:
        t = np.arange(r_in, r_out, h)
        pts = np.concatenate([c[0] + t, c[0] - t])[:, None]
    else:
        ax = np.arange(-r_out, r_out + h, h)
        g = np.stack(np.meshgrid(ax, ax, indexing="ij"), -1).reshape(-1, 2)
        r = np.linalg.norm(g, axis=1)
        pts = c + g[(r >= r_in) & (r <= r_out)]
    if len(x) == 0 or len(pts) == 0:
        return 0.0
    tree = cKDTree(x[:, keep])
    d, _ = tree.query(pts, distance_upper_bound=radius)
    return float(np.mean(np.isfinite(d)))


def nusselt_film(cells_across_h: int, h: float = 0.008, slope_deg: float = 30.0, length: float = 32.0,
                 params=None, upper_viscosity: float | None = None, floor: str = "wall") -> dict:
    """A Nusselt film of honey on a slope (SPEC §11): u(y) = (g sinθ/ν)(hy − y²/2), surface speed
    g sinθ h²/(2ν), start-up time constant 4h²/(π²ν).

    The flow along the slope is parallel (u_y = 0, ∂_x u = 0), so advection and pressure do nothing
    in the exact solution: the case drives the solver's viscous step alone, with the along-slope
    component of gravity, on the grid of a real particle film (the density level set from P2G, the
    no-slip floor, the free surface from the volume fractions). The film is `length`·h long: its
    end walls (no flow through them) reach in by several h, so the profile is read at the middle.
    Returns the steady profile's errors (after big implicit steps) and the time constant fitted to
    the surface speed's approach over [τ, 3τ] with dt = τ/20 (implicit Euler reads τ 2.5 % long).

    `upper_viscosity` (Pa·s): the film's upper half is a second liquid of that viscosity (per-particle
    μ, SPEC §11); the shear stress ρg sinθ (h − y) is then unchanged and u(y) = ∫₀ʸ ρg sinθ (h − s)/μ(s) ds
    (the time constant is not fitted: it has no single exponent).

    `floor`: "wall" (the domain's floor) or "collider" (a slab 2 cells thick lying on it: the film runs on
    a collider's no-slip face, as the blood-spurt's sheet on its wall)."""
    from . import transfer
    from .config import ViscosityParams
    from .materials import HONEY
    from .scene import LiquidBody, Scene, Solid
    from .shapes import Box
    from .solver import Simulation
    from .viscosity import ViscositySolver
    if floor not in ("wall", "collider"):
        raise ValueError(f"floor = {floor!r} is not valid: one of wall, collider")
    vp = params or ViscosityParams(tol=1e-7)
    t_start = time.perf_counter()
    L = length * h
    res = int(round(length * cells_across_h))
    off = 0 if floor == "wall" else 2               # cells of collider under the film
    y0 = off * L / res
    h1 = h if upper_viscosity is None else 0.5 * h
    bodies = [LiquidBody(Box((0.0, y0), (L, y0 + h1)))]
    if upper_viscosity is not None:
        if cells_across_h % 2:
            raise ValueError(f"cells_across_h = {cells_across_h}: a layered film needs an even number")
        bodies.append(LiquidBody(Box((0.0, y0 + h1), (L, y0 + h)), viscosity=float(upper_viscosity)))
    solids = [Solid(Box((-1.0, -1.0), (L + 1.0, y0)))] if off else []
    scene = Scene("film", 2, (L, 2 * h + y0), liquids=bodies, solids=solids, material=HONEY)
    sim = Simulation(scene, SolverParams(viscosity=ViscosityParams(enabled="false")), res=res)
    sim.cells_sort.sort(sim.p)
    transfer.p2g(sim.p, sim.cells_sort, sim.grid, sim.params.p2g_support, False)
    g = sim.grid
    vs = ViscositySolver(g, vp)
    mus = scene.viscosities()
    vs.set_viscosity(HONEY.viscosity if len(mus) == 1 else mus)
    vs.from_particles(sim.p)
    nu = HONEY.viscosity / HONEY.density
    nu2 = nu if upper_viscosity is None else upper_viscosity / HONEY.density
    gs = 9.81 * math.sin(math.radians(slope_deg))
    tau = 4 * h * h / (math.pi ** 2 * nu)
    prim = lambda y: h * y - y * y / 2  # noqa: E731  ∫(h − s) ds
    us_exact = gs * (prim(h1) / nu + (prim(h) - prim(h1)) / nu2)
    open_x = g.w.to_numpy()[..., 0] > 0
    n = int(math.ceil(cells_across_h))  # a film thinner than a cell has its liquid in the bottom row
    ix = g.res[0] // 2
    ys = (np.arange(n) + 0.5) * g.dx  # the liquid's x-faces in the middle column
    exact = np.where(ys < h1, gs / nu * prim(ys), gs * (prim(h1) / nu + (prim(ys) - prim(h1)) / nu2))
    iters = 0

    def run(dt, steps, record=False):
        nonlocal iters
        out, t = [], 0.0
        for _ in range(steps):
            u = g.u.to_numpy()
            u[..., 0] += np.where(open_x, gs * dt, 0.0).astype(np.float32)
            g.u.from_numpy(u)
            iters += vs.solve(dt, HONEY.density)["iters"]
            t += dt
            if record:
                out.append((t, float(g.u.to_numpy()[ix, off:off + n + 1, 0].max())))
        return out

    g.u.from_numpy(np.zeros(g.u.shape + (2,), np.float32))
    hist = np.array(run(tau / 20, 60, record=True))  # the approach, t ∈ (0, 3τ]
    sel = hist[:, 0] >= tau
    slope = np.polyfit(hist[sel, 0], np.log(np.maximum(us_exact - hist[sel, 1], 1e-30)), 1)[0]
    if upper_viscosity is not None:
        slope = float("nan")
    tau_slow = 4 * h * h / (math.pi ** 2 * min(nu, nu2))
    run(2 * tau_slow, 12)  # to the steady state: each big step leaves ≤ 1/3 of the slowest mode
    col = g.u.to_numpy()[ix, off:off + n + 1, 0]
    us = float(col.max())
    # the volume flux per unit width through the middle column's x-faces, each weighted by its liquid fraction
    # (what carries the particles): exactly g sinθ h³/(3ν) for one liquid
    resf = vs.resf
    vf = vs.vf.to_numpy().reshape(resf[1], resf[0], 2)[:, ix, 0]
    flux = float(g.dx * np.sum(vf[off:g.res[1]] * g.u.to_numpy()[ix, off:g.res[1], 0]))
    flux_exact = gs * h ** 3 / (3 * nu) if upper_viscosity is None else float("nan")
    return dict(case="nusselt_film" if upper_viscosity is None else "layered_film", cells_across_h=n, h_m=h, floor=floor,
                slope_deg=slope_deg, nu_m2_s=nu, upper_nu_m2_s=nu2,
                surface_speed=us, surface_speed_exact=us_exact, surface_error=us / us_exact - 1.0,
                flux_error=flux / flux_exact - 1.0,
                profile_error=float(np.max(np.abs(col[:n] - exact)) / us_exact),
                tau_s=-1.0 / slope, tau_exact_s=tau, tau_ratio=(-1.0 / slope) / tau,
                cg_iters=iters, wall_s=time.perf_counter() - t_start, cells=list(g.res))


def standing_wave(res: int = 32, amplitude: float = 0.004, periods: float = 1.5, sets: dict | None = None,
                  length: float = 0.1, depth: float = 0.03, width_cells: int = 8) -> dict:
    """The gravest sloshing mode of a tank (linear water waves): η = a cos(kx) cos(ωt), k = π/L,
    ω² = gk·tanh(kH) (Lamb §228), in a 3D tank `length` long, `depth` deep and `width_cells` cells wide
    (the mode is uniform across it), water at rest with its top displaced (inviscid: water's ν damps this
    mode at 2νk² ≈ 0.002/s; tension raises ω² by σk²/(ρg) ≈ 0.7 %, ω by 0.4 %: both off). The amplitude is read from
    the particles every 1/48 s: to first order in a/H, ⟨y·cos kx⟩ over the liquid's mass is a/2; a·cos(ωt + φ)
    + c is fitted. Energy: a linear standing wave trades its initial potential energy ¼ρga²·L·W for kinetic
    energy and back, so the largest kinetic energy in each half period should equal it; the ratio of the last
    half period's to the first's is how much the solver adds (> 1) or takes away (< 1)."""
    from dataclasses import dataclass

    from scipy.optimize import curve_fit

    from .config import apply_overrides
    from .materials import WATER
    from .scene import LiquidBody, Scene
    from .shapes import Shape
    from .solver import Simulation
    t_start = time.perf_counter()
    L, H, a0 = float(length), float(depth), float(amplitude)
    k = math.pi / L
    dx = L / res
    W = width_cells * dx

    @dataclass
    class _Displaced(Shape):
        def __post_init__(self):
            self.dim = 3

        def sdf(self, p):
            return p[:, 1] - (H + a0 * np.cos(k * p[:, 0]))

        def bounds(self):
            return np.zeros(3), np.array([L, H + a0, W])

    scene = Scene("standing_wave", 3, (L, 2 * H, W), liquids=[LiquidBody(_Displaced())], material=WATER,
                  res=res, frames=int(round(periods * 48)), fps=48.0)
    prm = apply_overrides(SolverParams(), {"viscosity.enabled": "false", "surface_tension.enabled": "false",
                                           **(sets or {})})
    sim = Simulation(scene, prm, res=res)
    g = prm.gravity
    om = math.sqrt(g * k * math.tanh(k * H))
    T = 2 * math.pi / om
    n = int(math.ceil(periods * T * 48))
    ts, amp, ke = [], [], []
    for f in range(n + 1):
        if f:
            sim.step(1.0 / 48)
        d = sim.p.numpy()
        m, x, v = d["m"], d["x"], d["v"]
        ts.append(sim.t)
        amp.append(2.0 * float(np.sum(m * x[:, 1] * np.cos(k * x[:, 0])) / np.sum(m)))
        ke.append(0.5 * float(np.sum(m * np.sum(v * v, axis=1))) * WATER.density * sim.d0 ** 3)
    ts, amp, ke = np.array(ts), np.array(amp), np.array(ke)
    fit = lambda t, a, w, ph, c: a * np.cos(w * t + ph) + c  # noqa: E731
    p, _ = curve_fit(fit, ts, amp, p0=[amp[0], om, 0.0, 0.0], maxfev=20000)
    pe0 = 0.25 * WATER.density * g * a0 * a0 * L * W
    half = int(round(0.5 * T * 48))
    ke_first = float(ke[:half + 1].max())
    ke_last = float(ke[-half - 1:].max())
    return dict(case="standing_wave", res=res, cells=list(sim.cells), particles=int(sim.p.n),
                amplitude_m=a0, amplitude_read_m=float(amp[0]), omega_exact=om, omega=float(abs(p[1])),
                period_error=float(om / abs(p[1]) - 1.0), fitted_amplitude_m=float(abs(p[0])),
                wave_energy_j=pe0, ke_first_half_j=ke_first, ke_last_half_j=ke_last,
                energy_ratio=ke_last / ke_first, substeps=int(sim.counters["substeps"]),
                volume_change=float(sim.pressure.last.get("volume", 0.0) / sim.pressure.V0 - 1.0),
                wall_s=time.perf_counter() - t_start, t=ts.tolist(), a=amp.tolist(), ke=ke.tolist())


def rotating_blob(dim: int = 2, res: int = 32, method: str = "variational", revolutions: float = 1.0,
                  viscosity: float = 10.0, flip_alpha: float = 1.0, coupling: str = "split",
                  advection: str = "trapezoid", transfer: str = "flip") -> dict:
    """A freely rotating blob (no gravity, μ = 10 Pa·s) keeps its angular momentum: a rigid rotation
    has no strain rate, so the full-stress viscous term leaves it alone (SPEC §11), while a
    component-wise Laplacian damps it. 2 revolutions per second, radius 1 cm in a 4 cm box; the
    substeps are far above the explicit viscous limit ρΔx²/μ. FLIP α = 1 by default so the PIC share
    (5 % per substep towards the grid) does not add its own damping to what is measured. A rigid
    rotation is a steady solution, so the blob also keeps its shape: `radius_ratio` is the particles'
    RMS distance from their centre at the end over the start."""
    from .config import CorrectionParams, SheetParams, ViscosityParams
    from .materials import Liquid
    from .scene import LiquidBody, Scene
    from .shapes import Sphere
    from .solver import Simulation
    t_start = time.perf_counter()
    L, R, rev_s = 0.04, 0.01, 2.0
    c = np.full(dim, 0.5 * L)
    mat = Liquid("syrup", 1000.0, viscosity, 0.0)
    scene = Scene("blob", dim, (L,) * dim, liquids=[LiquidBody(Sphere(tuple(c), R))], material=mat,
                  frames=10, fps=10)
    prm = SolverParams(gravity=0.0, flip_alpha=flip_alpha, sheets=SheetParams(enabled=False), advection=advection,
                       transfer=transfer,
                       correction=CorrectionParams(enabled=False),
                       viscosity=ViscosityParams(enabled="true", method=method, coupling=coupling))
    sim = Simulation(scene, prm, res=res)
    d = sim.p.numpy()
    om = 2 * math.pi * rev_s
    r = d["x"] - c
    v = np.zeros_like(d["x"])
    v[:, 0], v[:, 1] = -om * r[:, 1], om * r[:, 0]
    d["v"] = v
    d["c"] = np.zeros((len(v), dim, dim), np.float32)
    if transfer == "apic":  # the rotation's velocity gradient, as G2P would have left it
        d["c"][:, 0, 1], d["c"][:, 1, 0] = -om, om
    sim.p.load(d)
    sim._speed = float(np.abs(v).max())

    def Lz():
        q = sim.p.numpy()
        rr = q["x"] - q["x"].mean(0)
        return float(np.sum(q["m"] * (rr[:, 0] * q["v"][:, 1] - rr[:, 1] * q["v"][:, 0])))

    def radius():
        x = sim.p.numpy()["x"]
        return float(np.sqrt(np.mean(np.sum((x - x.mean(0)) ** 2, axis=1))))

    L0, r0 = Lz(), radius()
    frames = int(round(revolutions / rev_s * 20))
    iters, dts = 0, []
    for _ in range(frames):
        st = sim.step(0.05)
        iters += st["visc_iters"]
        dts.append(0.05 / st["substeps"])
    return dict(case="rotating_blob", dim=dim, res=res, method=method, coupling=coupling, revolutions=revolutions,
                advection=advection, transfer=transfer, momentum_ratio=Lz() / L0, drift_per_rev=(1.0 - Lz() / L0) / revolutions,
                radius_ratio=radius() / r0,
                dt_over_viscous_limit=min(dts) / (mat.density * sim.dx ** 2 / viscosity),
                cg_iters=iters, wall_s=time.perf_counter() - t_start)


def _drop_sim(dim: int, cells_per_diameter: int, sets: dict, R: float = 0.005, sigma: float = 0.0728,
              rho: float = 1000.0, box: float = 2.5, mu: float = 1e-3):
    """A drop of radius R (water's σ and ρ) at the centre of a box `box` diameters wide, no gravity."""
    from .config import apply_overrides
    from .materials import Liquid
    from .scene import LiquidBody, Scene
    from .shapes import Sphere
    from .solver import Simulation
    L = box * 2 * R
    c = (0.5 * L,) * dim
    scene = Scene("drop", dim, (L,) * dim, liquids=[LiquidBody(Sphere(c, R))], material=Liquid("w", rho, mu, sigma))
    prm = apply_overrides(SolverParams(gravity=0.0), {"surface_tension.enabled": "true",
                                                      "viscosity.enabled": "false", **sets})
    return Simulation(scene, prm, res=int(round(box * cells_per_diameter))), np.array(c)


def static_drop(dim: int = 2, cells_per_diameter: int = 16, sets: dict | None = None) -> dict:
    """Laplace's law (SPEC §10): inside a drop at rest the pressure exceeds the outside's by σ/R (2D)
    or 2σ/R (3D). Runs one capillary time √(ρR³/σ); reports the pressure jump's error (mean over the
    liquid cells within R/2 of the centre, at the last substep of each of the last five tenths: the
    largest deviation) and the spurious currents after one capillary time: the largest particle
    and grid speeds then, relative to √(σ/(ρR))."""
    R, sigma, rho = 0.005, 0.0728, 1000.0
    t_start = time.perf_counter()
    sim, c = _drop_sim(dim, cells_per_diameter, sets or {})
    tc = math.sqrt(rho * R ** 3 / sigma)
    U = math.sqrt(sigma / (rho * R))
    cc = sim.grid.cell_centres()
    inner = np.linalg.norm(cc - c, axis=1) < 0.5 * R
    spur_p = spur_g = 0.0
    dps = []
    for k in range(10):
        st = sim.step(tc / 10)
        if k == 9:
            spur_p = st["max_speed"] / U
            spur_g = float(np.abs(sim.grid.u.to_numpy()).max()) / U
        if k >= 5:
            q = sim.pressure.q.to_numpy()
            liq = inner & (sim.pressure.mtype.to_numpy()[:sim.grid.nc] == 1)
            dps.append(float(q[liq].mean()) * rho * sim.dx / sim.last_dt)
    exact = (dim - 1) * sigma / R
    return dict(case="static_drop", dim=dim, cells_per_diameter=cells_per_diameter, dp_pa=dps[-1], dp_exact_pa=exact,
                dp_error=dps[-1] / exact - 1.0, dp_error_max=max(abs(d / exact - 1.0) for d in dps),
                spurious_particles=spur_p, spurious_grid=spur_g, dt_limit=st["dt_limit"],
                wall_s=time.perf_counter() - t_start)


def oscillating_drop(dim: int = 2, cells_per_diameter: int = 16, eps: float = 0.1, periods: float = 2.0,
                     sets: dict | None = None) -> dict:
    """Mode-2 capillary oscillation of a drop (Rayleigh; SPEC §10): ω² = 6σ/(ρR³) in 2D, 8σ/(ρR³) in
    3D (inviscid). Started round with the mode's potential flow u = ∇(A(x² − y²)), amplitude ε·R; the
    deformation D(t) = ⟨x² − y²⟩ of the particles is fitted with a·sin(ωt + φ)·e^{−γt} + c over
    `periods` periods. Returns ω/ω_exact, the period's error and the fitted damping γ."""
    from scipy.optimize import curve_fit
    R, sigma, rho = 0.005, 0.0728, 1000.0
    t_start = time.perf_counter()
    sim, c = _drop_sim(dim, cells_per_diameter, sets or {})
    om = math.sqrt((6.0 if dim == 2 else 8.0) * sigma / (rho * R ** 3))
    T = 2 * math.pi / om
    A = 0.5 * eps * om
    d = sim.p.numpy()
    r = d["x"] - c
    v = np.zeros_like(r)
    v[:, 0], v[:, 1] = 2 * A * r[:, 0], -2 * A * r[:, 1]
    d["v"] = v
    sim.p.load(d)
    sim._speed = float(np.abs(v).max())
    n = int(30 * periods)
    ts, Ds = [0.0], [0.0]
    for _ in range(n):
        sim.step(periods * T / n)
        q = sim.p.numpy()["x"]
        rr = q - q.mean(0)
        ts.append(sim.t)
        Ds.append(float(np.mean(rr[:, 0] ** 2 - rr[:, 1] ** 2)))
    ts, Ds = np.array(ts), np.array(Ds)
    f = lambda t, a, w, ph, g, c0: a * np.sin(w * t + ph) * np.exp(-g * t) + c0  # noqa: E731
    p, _ = curve_fit(f, ts, Ds, p0=[max(abs(Ds.max()), 1e-12), om, 0.0, 0.0, 0.0], maxfev=20000)
    return dict(case="oscillating_drop", dim=dim, cells_per_diameter=cells_per_diameter, eps=eps,
                omega_ratio=float(p[1] / om), period_error=float(om / p[1] - 1.0), damping_per_s=float(p[3]),
                wall_s=time.perf_counter() - t_start)


def sheet_retraction(cells_thick: int = 4, res: int = 80, sets: dict | None = None) -> dict:
    """Taylor–Culick: the free end of a liquid sheet of thickness h retracts at V = √(2σ/(ρh))
    (SPEC §10; tension and the sheet stages together). A water strip (2D) `cells_thick` cells thick
    and half the 4 cm box long, no gravity; the end's speed is fitted over 10-20 ms (after the rim
    has formed: its time scale √(ρh³/σ) is 3.7 ms at 1 mm). The sheet stages run as by default
    (a resting strip takes no insertions: they need separating pairs)."""
    from .config import apply_overrides
    from .materials import WATER
    from .scene import LiquidBody, Scene
    from .shapes import Box
    from .solver import Simulation
    t_start = time.perf_counter()
    Lx, Ly = 0.04, 0.02
    dx = Lx / res
    h = cells_thick * dx
    scene = Scene("strip", 2, (Lx, Ly), liquids=[LiquidBody(Box((0.25 * Lx, 0.5 * Ly - h / 2),
                                                                (0.75 * Lx, 0.5 * Ly + h / 2)))], material=WATER)
    prm = apply_overrides(SolverParams(gravity=0.0), {"surface_tension.enabled": "true",
                                                      "viscosity.enabled": "false", **(sets or {})})
    sim = Simulation(scene, prm, res=res)
    V = math.sqrt(2 * WATER.surface_tension / (WATER.density * h))
    ts, xs, inserted = [], [], 0
    for _ in range(40):
        st = sim.step(5e-4)
        inserted += st["n_inserted"]
        ts.append(sim.t)
        xs.append(float(sim.p.numpy()["x"][:, 0].max()) + 0.5 * sim.d0)
    ts, xs = np.array(ts), np.array(xs)
    sel = ts >= 0.01
    v = -np.polyfit(ts[sel], xs[sel], 1)[0]
    return dict(case="sheet_retraction", cells_thick=cells_thick, h_m=h, v_tc=V, speed=float(v), ratio=float(v / V),
                retracted_m=float(xs[0] - xs[-1]), n_inserted=inserted, particles=sim.p.n,
                wall_s=time.perf_counter() - t_start)


def _wave_seed(sim, lam: float, H: float, a0: float):
    """Displace the seeded flat layer (depth H, width λ, floor at y = 0) as a small cosine wave displaces
    liquid: by the linear wave's Lagrangian displacement ξ = s·(−cosh(kY) sin(kX), sinh(kY) cos(kX)),
    divergence-free (its potential cosh(ky)cos(kx) is harmonic), 0 through the floor and the walls at
    x = 0, λ, and decaying with depth, so the lattice is strained only where the wave moves liquid.
    (Until session 23 the lattice was mapped onto the wavy column, x = X + a0/(kH)·sin(kX), y·h(X)/H: area
    preserving, but it strains every row down to the floor by ±a0/H, and the position correction's
    springs relax that strain, carrying area sideways where the real flow is at rest: the amplitude read
    a drift of −0.075·a0 at 24 cells per wavelength, RMS/a0 0.086 against 0.034 without the correction.)
    s is set so that the particles' area mode reads a0 (the lattice's rows read 0.998 of the integral at 16
    cells per wavelength). Returns the amplitude reader a = (2/λ)·Σ_p A_p cos(k x_p)."""
    k = 2 * math.pi / lam
    d = sim.p.numpy()
    X, Y = d["x"][:, 0].copy(), d["x"][:, 1].copy()
    area = lam * H / len(X)

    def mode(x):
        return 2.0 / lam * area * float(np.cos(k * x).sum())

    s = a0 / math.sinh(k * H)
    for _ in range(2):  # the mode is linear in s to O((ka0)²)
        s *= a0 / mode(X - s * np.cosh(k * Y) * np.sin(k * X))
    d["x"][:, 0] = X - s * np.cosh(k * Y) * np.sin(k * X)
    d["x"][:, 1] = Y + s * np.sinh(k * Y) * np.cos(k * X)
    sim.p.load(d)
    return lambda: mode(sim.p.numpy()["x"][:, 0])


def _wave_sim(cells_per_wavelength: int, a0: float, nu: float, sets: dict):
    """The capillary wave's box (λ = H = 1 m, 1.5 λ tall, σ/ρ = 1 m³/s², kinematic viscosity ν, no gravity,
    tension on), seeded by `_wave_seed`: the simulation and its amplitude reader."""
    from .config import apply_overrides
    from .materials import Liquid
    from .scene import LiquidBody, Scene
    from .shapes import Box
    from .solver import Simulation
    lam, rho, sigma, H = 1.0, 1.0, 1.0, 1.0
    scene = Scene("capillary-wave", 2, (lam, 1.5 * lam), liquids=[LiquidBody(Box((0.0, 0.0), (lam, H)))],
                  material=Liquid("wave", rho, rho * nu, sigma))
    prm = apply_overrides(SolverParams(gravity=0.0), {"surface_tension.enabled": "true", **sets})
    sim = Simulation(scene, prm, res=int(round(1.5 * cells_per_wavelength)))
    return sim, _wave_seed(sim, lam, H, a0)


def capillary_dispersion(cells_per_wavelength: int = 16, sets: dict | None = None, dt: float = 5e-3) -> dict:
    """The discrete capillary dispersion relation, from one substep: a cosine wave at rest
    (`capillary_wave`'s setup, a0 = 0.16Δx so that the surface stays between the same cells at every
    resolution, no viscosity, gravity, position correction or sheet stage) moves in its first substep by
    Δa = −½ω²a0·dt² (either advection: the leapfrog's first half kick, the trapezoid's half velocity), so
    ω²/(σk³/ρ) = −2Δa/(a0·ω0²·dt²). dt = 5 ms is above the capillary limit at fine grids, harmless in one
    step from rest (ω·dt ≤ 0.08), and keeps the particles' float32 displacement well above its rounding.
    `sets={"kappa": "exact"}` replaces the solver's κ by the exact a0k²cos(kx) (what the step itself loses)."""
    sets = dict(sets or {})
    exact = sets.pop("kappa", "solver") == "exact"
    rho, sigma, k = 1.0, 1.0, 2 * math.pi
    a0 = 0.16 / cells_per_wavelength
    sim, amplitude = _wave_sim(cells_per_wavelength, a0, 0.0, {
        "viscosity.enabled": "false", "correction.enabled": "false", "sheets.enabled": "false",
        "pressure.volume_correction": "false", "pressure.density_correction": "0", **sets})
    if exact:
        tension, fill = sim.tension, sim.tension.apply
        nx, ny = sim.grid.res
        xc = (np.arange(nx) + 0.5) * sim.grid.dx
        kap = np.tile(a0 * k * k * np.cos(k * xc), ny).astype(np.float32)

        def apply(pressure, kick):
            fill(pressure, kick)
            pressure.kappa.from_numpy(kap)
        tension.apply = apply
    a_start = amplitude()
    sim.substep(dt)
    om0_2 = sigma * k ** 3 / rho
    return dict(case="capillary_dispersion", cells_per_wavelength=cells_per_wavelength, kappa="exact" if exact else "solver",
                omega2_ratio=float(-2.0 * (amplitude() - a_start) / (a_start * om0_2 * dt * dt)))


def capillary_wave(cells_per_wavelength: int = 16, nu: float = 0.01, tau_end: float = 25.0, a0: float = 0.01,
                   sets: dict | None = None) -> dict:
    """A small capillary wave on deep liquid against Prosperetti's (1981) exact initial-value solution
    (SPEC §10; `reference/prosperetti1981_*`): λ = 1 m, σ/ρ = 1 m³/s², ν = 0.01 or 0.001 m²/s, g = 0,
    a0 = 0.01λ, at rest at t = 0. Surface tension and the viscous solve together.

    The liquid is λ deep (e^{-kH} = 0.2 %), the box λ wide with free-slip walls at the wave's crest
    and trough (x = 0, λ: the cosine mode's symmetry planes), so the viscous solve runs with
    `viscosity.wall_slip=true`. The seeded flat lattice is displaced as the wave itself displaces
    liquid (`_wave_seed`). The amplitude is the mode's projection of the liquid's area,
    a = (2/λ)∫∫ cos(kx) dA = (2/λ)·Σ_p A_p cos(k x_p), exact for area-carrying particles; it is
    read at every fourth row of the table up to ω0·t = `tau_end` and compared as RMS(a − a_ref)/a0;
    a damped cosine fitted to both gives the frequency's ratio and the two decay rates.
    """
    from scipy.optimize import curve_fit

    if nu not in (0.01, 0.001):
        raise ValueError(f"nu = {nu}: the reference tables are for ν = 0.01 and 0.001 m²/s")
    ref = reference.load(f"prosperetti1981_onefluid_lambda1_sigma1_rho1_nu{nu:g}_a0.01.csv")
    t_start = time.perf_counter()
    lam, rho, sigma = 1.0, 1.0, 1.0
    k = 2 * math.pi / lam
    sim, amplitude = _wave_sim(cells_per_wavelength, a0, nu, {"viscosity.enabled": "true",
                                                               "viscosity.wall_slip": "true", **(sets or {})})

    sel = ref["tau"] <= tau_end + 1e-9
    t_ref, a_ref = ref["t"][sel], ref["a"][sel] * (a0 / 0.01)  # linear theory: the table scales
    stride = 4
    ts, amps, substeps = [0.0], [amplitude()], 0
    for t in t_ref[stride::stride]:
        substeps += sim.step(t - sim.t)["substeps"]
        ts.append(sim.t)
        amps.append(amplitude())
    ts, amps = np.array(ts), np.array(amps)
    a_at = np.interp(ts, t_ref, a_ref)
    err = amps - a_at
    om0 = math.sqrt(sigma * k ** 3 / rho)
    f = lambda t, A, w, ph, g, c: A * np.cos(w * t + ph) * np.exp(-g * t) + c  # noqa: E731
    fits = [curve_fit(f, ts, y, p0=[a0, om0, 0.0, 2 * nu * k * k, 0.0], maxfev=20000)[0] for y in (amps, a_at)]
    return dict(case="capillary_wave", cells_per_wavelength=cells_per_wavelength, nu_m2_s=nu, tau_end=tau_end,
                rms_over_a0=float(np.sqrt(np.mean(err ** 2)) / a0), max_over_a0=float(np.abs(err).max() / a0),
                a_initial_over_a0=float(amps[0] / a0), omega_ratio=float(fits[0][1] / fits[1][1]),
                decay_per_s=float(fits[0][3]), decay_ref_per_s=float(fits[1][3]), substeps=substeps,
                t=ts.tolist(), a=amps.tolist(), a_ref=a_at.tolist(), wall_s=time.perf_counter() - t_start)


def _stretch(sim, centres, R: float, eps: float) -> None:
    """Each drop (the particles within 1.5 R of a centre) stretched to the spheroid y·(1 + ε), the other
    axes shrunk to keep its volume."""
    d = sim.p.numpy()
    dim = d["x"].shape[1]
    for c in centres:
        sel = np.linalg.norm(d["x"] - c, axis=1) < 1.5 * R
        r = d["x"][sel] - c
        r[:, 1] *= 1.0 + eps
        for a in range(dim):
            if a != 1:
                r[:, a] /= math.sqrt(1.0 + eps) if dim == 3 else (1.0 + eps)
        d["x"][sel] = r + c
    sim.p.load(d)


def _deformation(x) -> float:
    """A drop's mode-2 deformation D = ⟨y²⟩ − ⟨x²⟩ about its centre, from its particles' positions."""
    z = x - x.mean(0)
    return float(np.mean(z[:, 1] ** 2) - np.mean(z[:, 0] ** 2))


def _decay_rate(ts, Ds, s_exact: float) -> float:
    """D's rate of decay (1/s): log-linear fit over t·s_exact ≥ 0.2 (the higher modes have gone by then)."""
    ts, Ds = np.asarray(ts), np.asarray(Ds)
    sel = (ts * s_exact >= 0.2) & (Ds > 0)
    return float(-np.polyfit(ts[sel], np.log(Ds[sel]), 1)[0])


def viscous_pair(cells_per_diameter: int = 8, ohnesorge: float = 10.0, ratio: float = 0.5, eps: float = 0.1,
                 dim: int = 2, sets: dict | None = None) -> dict:
    """Per-particle viscosity with tension: two overdamped drops side by side in one box, one of μ (from
    Oh, as `viscous_drop`) and one of `ratio`·μ, each stretched into a mode-2 spheroid at rest. In Stokes
    flow a drop's relaxation rate is σ/(μR) times a number of its shape alone (dimensional analysis; the
    inertial correction is O(1/Oh²)), so the thinner drop relaxes 1/ratio times faster: each drop's
    D = ⟨y²⟩ − ⟨x²⟩ is fitted log-linear over t·s ∈ [0.2, 1], s = (20/19)σ/(μR). Each drop lies 4 cells
    from its walls (5 mm drops, 8 cells across: a box of 4 × 2 diameters), where tension's heights once
    pulled drops apart onto the walls. Also returns how far each drop's centre moved."""
    from .config import apply_overrides
    from .materials import Liquid
    from .scene import LiquidBody, Scene
    from .shapes import Sphere
    from .solver import Simulation
    R, sigma, rho = 0.005, 0.0728, 1000.0
    mu = ohnesorge * math.sqrt(rho * sigma * R)
    t_start = time.perf_counter()
    size = (8 * R,) + (4 * R,) * (dim - 1)
    cs = [np.array((2 * R,) + (2 * R,) * (dim - 1)), np.array((6 * R,) + (2 * R,) * (dim - 1))]
    bodies = [LiquidBody(Sphere(tuple(cs[0]), R)), LiquidBody(Sphere(tuple(cs[1]), R), viscosity=ratio * mu)]
    scene = Scene("pair", dim, size, liquids=bodies, material=Liquid("w", rho, mu, sigma))
    prm = apply_overrides(SolverParams(gravity=0.0), {"surface_tension.enabled": "true", "viscosity.enabled": "true",
                                                      **(sets or {})})
    sim = Simulation(scene, prm, res=4 * cells_per_diameter)
    _stretch(sim, cs, R, eps)
    s_exact = 20.0 / 19.0 * sigma / (mu * R)

    def drops():
        x = sim.p.numpy()["x"]
        return [x[(x[:, 0] > 4 * R) == bool(k)] for k in (0, 1)]

    ts, Ds = [0.0], [[_deformation(q) for q in drops()]]
    for _ in range(20):
        sim.step(1.0 / s_exact / 20)
        ts.append(sim.t)
        Ds.append([_deformation(q) for q in drops()])
    Ds = np.array(Ds)
    rates = [_decay_rate(ts, Ds[:, k], s_exact) for k in (0, 1)]
    moved = [float(np.linalg.norm(q.mean(0) - c)) for q, c in zip(drops(), cs)]
    return dict(case="viscous_pair", dim=dim, cells_per_diameter=cells_per_diameter, ohnesorge=ohnesorge,
                viscosity_ratio=ratio, rate_over_s=[r / s_exact for r in rates], rate_ratio=rates[1] / rates[0],
                rate_ratio_exact=1.0 / ratio, moved_m=moved, wall_s=time.perf_counter() - t_start)


def viscous_drop(cells_per_diameter: int = 12, ohnesorge: float = 10.0, eps: float = 0.1, dim: int = 3,
                 duration: float = 1.0, sets: dict | None = None) -> dict:
    """An overdamped drop (Oh = μ/√(ρσR) ≫ 1, no gravity) relaxing from a mode-2 deformation: in Stokes
    flow the deformation decays as e^{−st} with s = (20/19)·σ/(μR) (3D; the λ → ∞ limit of Taylor's
    and Rallison's 40(λ + 1)/((2λ + 3)(19λ + 16))·σ/(μ_o R); SPEC §10), with inertia's correction
    O(1/Oh²). Tension and the viscous solve together. The drop (water's ρ and σ, R = 5 mm, μ from
    Oh) starts as the spheroid y·(1 + ε), x·(1 + ε)^{−½}, at rest; D = ⟨y²⟩ − ⟨x²⟩ of the particles
    is fitted as log-linear over t ∈ [0.2, `duration`]/s (the higher modes have gone by then; later
    the decay slows towards a floor of ~6 % of D0, so a long window reads a smaller rate: at 8 cells
    the coupled solve read 1.06 over [0.2, 1], 0.975 over [0.3, 2])."""
    R, sigma, rho = 0.005, 0.0728, 1000.0
    mu = ohnesorge * math.sqrt(rho * sigma * R)
    t_start = time.perf_counter()
    sim, c = _drop_sim(dim, cells_per_diameter, {"viscosity.enabled": "true", **(sets or {})}, box=2.0, mu=mu)
    s_exact = 20.0 / 19.0 * sigma / (mu * R)
    _stretch(sim, [c], R, eps)

    def deformation():
        return _deformation(sim.p.numpy()["x"])

    ts, Ds, iters, substeps = [0.0], [deformation()], 0, 0
    n = int(round(20 * duration))
    for _ in range(n):
        st = sim.step(duration / s_exact / n)
        iters += st["visc_iters"]
        substeps += st["substeps"]
        ts.append(sim.t)
        Ds.append(deformation())
    ts, Ds = np.array(ts), np.array(Ds)
    s = _decay_rate(ts, Ds, s_exact)
    return dict(case="viscous_drop", dim=dim, cells_per_diameter=cells_per_diameter, ohnesorge=ohnesorge,
                mu_pa_s=mu, rate_per_s=float(s), rate_exact_per_s=s_exact, rate_ratio=float(s / s_exact),
                D0_over_R2=Ds[0] / R ** 2, D_end_over_D0=float(Ds[-1] / Ds[0]), substeps=substeps, visc_iters=iters,
                t=ts.tolist(), D=Ds.tolist(), wall_s=time.perf_counter() - t_start)


def coil_from_cache(run_dir, first_frame: int = 1, axis=None, slab: float | None = None) -> dict:
    """The laying point of a falling viscous rope, frame by frame, from a run's particle cache (SPEC §11:
    steady coiling lays the rope down at its own speed, Ω·R = U₁).

    Down from the nozzle in slabs one cell thick, the rope is the run of slabs whose particles lie
    within `max_spread` of their own centre; the first wider slab is the pile. The lowest rope slab gives
    the laying point (its centre: R its distance from the nozzle's axis, θ its angle) and U₁ (the
    particles' mean speed there: the rope's own speed, which the plate takes up as Ω·R; its downward
    part alone is less where the rope bends over onto the coil, 0.057 against 0.069 m/s). Ω is θ's advance over the frames between which it is clear
    (the laying point off the axis, by ≤ a quarter turn: `clear_steps` their share); the rope circles
    when θ so advances one way by more than a turn, ≥ 80 % of the steps are clear and the laying points
    spread about as much across as along (`roundness` ≥ 0.5: a fold lays them along a line)."""
    import json
    from pathlib import Path

    from .io import read_ply
    d = Path(run_dir)
    meta = json.loads((d / "scene.json").read_text())
    dx = meta["grid"]["dx_m"]
    fps = meta["run"]["fps"]
    em = meta["scene"]["emitters"][0]
    c = np.asarray(axis if axis is not None else em["center"], float)
    r0 = float(em["radius"])
    h = slab or dx
    max_spread = 1.75 * r0
    rows = []
    for f in sorted((d / "particles").glob("*.ply")):
        frame = int(f.stem)
        if frame < first_frame:
            continue
        el = read_ply(f)
        x = np.stack([el["x"], el["y"], el["z"]], 1).astype(float)
        speed = np.linalg.norm(np.stack([el["vx"], el["vy"], el["vz"]], 1).astype(float), axis=1)
        y = x[:, 1]
        last = None
        for ylo in np.arange(y.max() - h, 0.0, -h):
            s = (y >= ylo) & (y < ylo + h)
            if s.sum() < 4:
                break
            cen = x[s][:, [0, 2]].mean(0)
            if np.hypot(*(x[s][:, [0, 2]] - cen).T).max() > max_spread:
                break
            last = (ylo, cen, float(speed[s].mean()))
        if last is None:
            continue
        ylo, cen, u1 = last
        off = cen - c[[0, 2]]
        rows.append(dict(frame=frame, t=frame / fps, y=float(ylo), R=float(np.hypot(*off)),
                         theta=float(np.arctan2(off[1], off[0])), U1=u1))
    if len(rows) < 3:
        return dict(rows=rows, circling=False)
    t = np.array([r["t"] for r in rows])
    Rs = np.array([r["R"] for r in rows])
    xy = Rs[:, None] * np.column_stack([np.cos([r["theta"] for r in rows]), np.sin([r["theta"] for r in rows])])
    # a step between frames has a sense of rotation only where the laying point stays off the axis and
    # turns by less than a quarter turn: a fold swings the laying point through the axis, where θ jumps
    # by ~π either way (unwrapped, those jumps read as one-way turns of a folding rope)
    dth = np.angle(np.exp(1j * np.diff([r["theta"] for r in rows])))
    off_axis = np.minimum(Rs[:-1], Rs[1:]) >= 0.25 * np.percentile(Rs, 90)
    clear = off_axis & (np.abs(dth) < 0.5 * np.pi)
    steps = dth[clear]
    one_way = float(np.abs(np.sum(steps)))
    dt = np.diff(t)[clear]
    omega = float(np.sum(steps) / np.sum(dt)) if dt.size else float("nan")
    # roundness: the laying points' two principal spreads about the axis, minor/major (a circle 1, a fold ~0)
    ev = np.linalg.eigvalsh(xy.T @ xy / len(xy))
    roundness = float(np.sqrt(max(ev[0], 0.0) / ev[1])) if ev[1] > 0 else 0.0
    R = float(np.median(Rs))
    U1 = float(np.median([r["U1"] for r in rows]))
    # Ω and R are taken about the nozzle's axis; where the pile (and the coil on it) has drifted off the
    # axis, R from the axis overstates the coil's own radius and Ω·R the laying point's speed. That speed
    # itself, the chord between frames over their interval (clear steps; a chord of the ~0.5 rad a frame
    # turns is 1 % short of its arc), needs no centre
    v = np.linalg.norm(np.diff(xy, axis=0), axis=1)[clear] / dt if dt.size else np.array([])
    lay = float(np.median(v)) if v.size else float("nan")
    return dict(rows=rows, omega_rad_s=omega, R_m=R, U1_m_s=U1, turns=one_way / (2 * np.pi),
                clear_steps=float(np.mean(clear)), roundness=roundness,
                circling=bool(one_way > 2 * np.pi and np.mean(clear) >= 0.8 and roundness >= 0.5
                              and np.mean(np.sign(steps) == np.sign(omega)) > 0.8),
                omega_R_over_U1=abs(omega) * R / U1 if U1 > 0 else float("nan"),
                laying_speed_m_s=lay, laying_speed_over_U1=lay / U1 if U1 > 0 else float("nan"))


def manufactured_poisson(n: int, dim: int = 2) -> dict:
    """The free-surface pressure solve on a manufactured solution: ∇²p = f in a disc/ball of radius R
    with p = 0 on its edge (the ghost-fluid Dirichlet condition), p = (R² − r²)·eˣ; returns the
    largest error over the liquid cells (absolute, and relative to max |p|) and the MGPCG iterations."""
    from .config import PressureParams
    from .grid import AIR, LIQUID, Grid
    from .pressure import PressureSolver
    t_start = time.perf_counter()
    L, R = 1.0, 0.37
    dx = L / n
    grid = Grid(dim, (n,) * dim, dx)
    solver = PressureSolver(grid, PressureParams(tol=1e-10, max_iters=2000))
    xc = grid.cell_centres()
    c = np.full(dim, 0.5 * L) + 0.013  # off-centre: no symmetry with the grid
    d = xc - c
    r2 = np.sum(d * d, axis=1)
    phi = np.sqrt(r2) - R
    exact = (R * R - r2) * np.exp(xc[:, 0])
    f = np.exp(xc[:, 0]) * (-2 * dim - 4 * d[:, 0] + (R * R - r2))
    grid.ctype.from_numpy(np.where(phi < 0, LIQUID, AIR).astype(np.int32))
    grid.rho.from_numpy((0.5 - phi / L).astype(np.float32))  # φ = ½ − ρ: the same zero crossing
    grid.u.from_numpy(np.zeros(grid.u.shape + (dim,), np.float32))
    solver.assemble(1.0)
    b = np.where(phi < 0, -f * dx * dx, 0.0)
    solver.b.from_numpy(b)
    iters, _ = solver.solve(1e-12 * np.abs(b).max())
    q = solver.q.to_numpy()
    inside = phi < 0
    err = float(np.abs(q[inside] - exact[inside]).max())
    return dict(case="manufactured_poisson", n=n, dim=dim, max_error=err,
                rel_error=err / float(np.abs(exact[inside]).max()), iters=iters, wall_s=time.perf_counter() - t_start)


def surface_noise(mesh, d0: float, size, wall_gap: float = 6.0):
    """How rough a calm pool's top surface is at the particle scale: (RMS over the top of the mean
    curvature H = ½(h_xx + h_zz) of its height h(x, z), × d0; the height map (m), NaN where it has none,
    for frame-to-frame comparisons). h is the upper envelope of the mesh: in each d0 × d0 column at least
    `wall_gap`·d0 from the side walls, the highest vertex, linearly interpolated from the surface's
    vertices (so drops below the top and the undersides of overhangs do not count). A flat calm pool's
    answer is 0: what this reads is noise (or waves at the particle scale)."""
    from scipy.interpolate import griddata
    size = np.asarray(size, float)
    v = np.asarray(mesh.vertices)
    g = wall_gap * d0
    gx = np.arange(g, size[0] - g, d0)
    gz = np.arange(g, size[2] - g, d0)
    X, Z = np.meshgrid(gx, gz, indexing="ij")
    ij = np.floor((v[:, [0, 2]] - g) / d0 + 0.5).astype(int)
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < len(gx)) & (ij[:, 1] >= 0) & (ij[:, 1] < len(gz))
    if ok.sum() < 3:
        return float("nan"), np.full(X.shape, np.nan)
    key = ij[ok, 0] * len(gz) + ij[ok, 1]
    order = np.lexsort((-v[ok, 1], key))          # per column, the highest vertex first
    first = np.r_[True, key[order][1:] != key[order][:-1]]
    top = np.nonzero(ok)[0][order[first]]
    height = griddata(v[top][:, [0, 2]], v[top][:, 1], (X, Z), method="linear")
    H = 0.5 * (height[2:, 1:-1] + height[:-2, 1:-1] + height[1:-1, 2:] + height[1:-1, :-2] - 4 * height[1:-1, 1:-1]) / d0 ** 2
    return float(np.sqrt(np.nanmean(H ** 2)) * d0), height
