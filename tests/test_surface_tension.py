"""Surface tension as a ghost-fluid pressure jump (SPEC §10) against known answers, and its hard cases."""
import math

import numpy as np
import pytest

from taichi_sheets.config import SolverParams, SurfaceTensionParams, apply_overrides
from taichi_sheets.materials import WATER, Liquid
from taichi_sheets.scene import LiquidBody, Scene
from taichi_sheets.scenes import load_scene
from taichi_sheets.shapes import Sphere
from taichi_sheets.solver import Simulation
from taichi_sheets.surface_tension import capillary_dt, needed
from taichi_sheets.validation import capillary_dispersion, capillary_wave, oscillating_drop, static_drop


@pytest.mark.parametrize("dim", [2, 3])
def test_static_drop_has_the_laplace_pressure_and_small_spurious_currents(dim):
    r = static_drop(dim, 16)
    print(r)
    assert abs(r["dp_error_max"]) <= 0.05, r       # measured: 2D 1.9 %, 3D 2.8 % (heights)
    assert r["spurious_particles"] <= 0.05, r      # ≤ 5 % of √(σ/(ρR)); measured 2D 0.4 %, 3D 4.9 % (the flat κ
    # filter; 2 % with two box passes, 9.4 % with one)
    assert r["dt_limit"] == "capillary"


@pytest.mark.parametrize("cells, bound", [(16, 0.03), (32, 0.015)])
def test_oscillating_drop_mode_2_period(cells, bound):
    r = oscillating_drop(2, cells)
    print(r)
    # Rayleigh's ω² = 6σ/(ρR³), the 3 % at 16 cells per diameter and 1.5 % at 32. Measured with
    # heights and the dispersion κ filter (2D's default since session 23): 0.05 % / 0.4 % long; with the
    # sharp filter (κ right, the step's own loss left) 1.3 % / 1.2 %; with the flat filter 3.5 % / 2.0 %
    # (its f'(1) = 0 leaves the five-column fit's 1 − 0.37θ² and the B-spline's sinc³ in κ), two box passes
    # 5.8 % / 3.3 %. 3D (flat) 2.4 % at 16, within the 5 %
    assert abs(r["period_error"]) <= bound, r


@pytest.mark.parametrize("cells", [16, 24])
def test_the_discrete_capillary_dispersion_is_sigma_k3_over_rho(cells):
    """A cosine surface at rest, one substep (`validation.capillary_dispersion`): ω²/(σk³/ρ) of the whole
    discrete chain (heights, κ filter, ghost-fluid projection, G2P, advection) within 1 %. Measured with
    the dispersion filter (2D's default): 0.963 / 0.9945 / 1.005 / 1.002 at 12 / 16 / 24 / 32 cells per
    wavelength; with the sharp filter 0.909 / 0.959 / 0.987 / 0.991; with the exact κ 0.940 / 0.965 /
    0.986 / 0.990 (the step's own loss, 1 − 0.21(kΔx)², which the dispersion filter was fitted to undo)."""
    r = capillary_dispersion(cells)
    print(r)
    assert abs(r["omega2_ratio"] - 1.0) <= 0.01, r
    if cells == 16:
        sharp = capillary_dispersion(16, {"surface_tension.smoothing_filter": "sharp"})["omega2_ratio"]
        exact = capillary_dispersion(16, {"kappa": "exact"})["omega2_ratio"]
        print(sharp, exact)
        assert sharp < 0.97 and 0.955 <= exact <= 0.975, (sharp, exact)


def test_capillary_wave_follows_prosperettis_solution():
    """Tension and viscosity together against Prosperetti (1981), 16 cells per wavelength, with the solver's
    defaults (trapezoid, FLIP). Measured: RMS/a0 0.25, frequency 6 % low, decay 1.73/s against 0.70/s (the
    surface's PIC fraction α = 0.5 averages the wave's strain away and takes its frequency with it: with
    APIC, below, ω is within 1 %). Before session 23 (the sharp κ filter, the column seed) 0.28 and 7 % low.
    With the tension jump taken in both halves of the split projection (the bug before session 6) the wave
    ran 1.4× too fast."""
    r = capillary_wave(16, 0.01)
    print({k: v for k, v in r.items() if k not in ("t", "a", "a_ref")})
    assert abs(r["a_initial_over_a0"] - 1.0) < 1e-3, r
    assert 0.9 <= r["omega_ratio"] <= 1.05, r
    assert r["decay_ref_per_s"] <= r["decay_per_s"] <= 3.0 * r["decay_ref_per_s"], r
    assert r["rms_over_a0"] <= 0.3, r


@pytest.mark.parametrize("cells, rms", [(16, 0.05), pytest.param(32, 0.01, marks=pytest.mark.slow)])
def test_capillary_wave_with_the_leapfrog_and_apic(cells, rms):
    """The same wave with `advection=leapfrog, transfer=apic`: APIC's affine velocity keeps the wave's strain
    through the surface's PIC share, and the leapfrog adds no energy (with APIC and the trapezoid the wave
    decayed at 0.51/s, under the reference's 0.70: the trapezoid's gain shows once the transfer no longer
    hides it). The issue's target, RMS/a0 ≤ 0.05 at 16 cells per wavelength. Measured (session 23): 0.391 /
    0.035 / 0.005 at 8 / 16 / 32 (ω 0.886 / 0.992 / 1.0005, decay 1.01 / 0.77 / 0.695 per s against
    0.699); VOF (Gerris, Popinet 2009) 0.14 / 0.019 / 0.006. Before session 23: 0.105 / 0.056 at 16 / 32,
    from the step's own 4 % low ω² (the dispersion filter), the position correction pushing the surface
    into the walls (its wall rule) and the one-sided κ average at the walls (folded now)."""
    r = capillary_wave(cells, 0.01, sets={"advection": "leapfrog", "transfer": "apic"})
    print({k: v for k, v in r.items() if k not in ("t", "a", "a_ref")})
    assert r["rms_over_a0"] <= rms, r
    assert abs(r["omega_ratio"] - 1.0) <= (0.015 if cells == 16 else 0.005), r
    assert abs(r["decay_per_s"] / r["decay_ref_per_s"] - 1.0) <= (0.15 if cells == 16 else 0.05), r


def test_drops_near_walls_stay_where_they_are():
    """Round drops at rest (2D, 8 cells across, no gravity) 2 and 3 cells from the side walls and 4 from
    floor and lid: tension must not move them (a closed surface's σκn sums to zero). Measured: they
    stay to 1e-6 m over 0.1 s; while height columns stopped at the walls (and, within 2 cells, read the
    drop's own mirror image as liquid beyond the air) the near side's κ fell back to the level set's,
    and each drop moved 0.36 mm towards its wall (a drop 1 cell away: 3.2 mm, onto it)."""
    L, R, res = 0.04, 0.005, 32
    dx = L / res
    cs = [(2 * dx + R, 0.01), (L - 3 * dx - R, 0.01)]
    scene = Scene("walls", 2, (L, 0.02), liquids=[LiquidBody(Sphere(c, R)) for c in cs], material=WATER)
    sim = Simulation(scene, apply_overrides(SolverParams(gravity=0.0), {"surface_tension.enabled": "true"}), res=res)
    for _ in range(2):
        sim.step(0.05)
    x = sim.p.numpy()["x"]
    for k, c in enumerate(cs):
        q = x[(x[:, 0] > 0.5 * L) == bool(k)]
        assert np.abs(q.mean(0) - c).max() <= 2e-5, (k, q.mean(0) - c)   # 1.6 % of a cell


@pytest.mark.parametrize("dim", [2, 3])
def test_tiny_drops_under_strong_tension_stay_finite_with_exact_mass(dim):
    """Drops two cells across with 1 N/m (14× water's): the curvature clamp keeps them stable."""
    L = 0.01
    res = 20 if dim == 2 else 12
    dx = L / res
    drops = [LiquidBody(Sphere(tuple(0.5 * L + k * 3 * dx * (i == 0) for i in range(dim)), dx)) for k in (-1, 1)]
    scene = Scene("tiny", dim, (L,) * dim, liquids=drops, material=Liquid("strong", 1000.0, 1e-3, 1.0))
    sim = Simulation(scene, apply_overrides(SolverParams(), {"surface_tension.enabled": "true"}), res=res)
    m0 = sim.p.total_mass()
    for _ in range(5):
        st = sim.step(2e-3)
        assert np.isfinite(st["max_speed"]) and st["max_speed"] < 10.0, st
    assert sim.p.total_mass() == m0
    assert np.all(np.isfinite(sim.p.numpy()["x"]))


def test_a_drop_in_a_corner_settles_without_blowing_up():
    L = 0.02
    scene = Scene("corner", 2, (L, L), liquids=[LiquidBody(Sphere((0.0, 0.0), 0.3 * L))], material=WATER)
    sim = Simulation(scene, apply_overrides(SolverParams(), {"surface_tension.enabled": "true"}), res=32)
    m0 = sim.p.total_mass()
    for _ in range(6):
        st = sim.step(0.01)
    assert np.isfinite(st["max_speed"]) and st["max_speed"] < 0.5, st
    assert sim.p.total_mass() == m0


def test_tension_runs_where_the_capillary_length_is_resolved():
    p = SurfaceTensionParams()
    crown = load_scene("crown", 3)
    dx = crown.size[0] / 64
    assert needed(p, 1000.0, 0.0728, 9.81, dx)[0]                  # 0.5 mm cells: Bo = 0.03
    on, why = needed(p, 1000.0, 0.0728, 9.81, 0.73 / 64)            # the dam break's 11 mm cells
    assert not on and "ρgΔx²/σ" in why
    assert needed(p, 1000.0, 0.0728, 0.0, 1.0)[0]                   # no gravity: tension always matters
    assert not needed(SurfaceTensionParams(enabled="false"), 1000.0, 0.0728, 9.81, dx)[0]
    assert not needed(SurfaceTensionParams(enabled="true"), 1000.0, 0.0, 9.81, dx)[0]  # σ = 0: nothing to do
    sim = Simulation(crown, res=32)
    assert sim.tension is not None
    assert sim.dt_limit() <= capillary_dt(1000.0, 0.0728, sim.dx) * (1 + 1e-12)
    assert sim._dt_by == "cfl"  # 1 mm cells: the capillary limit (1.5 ms) lies above the CFL's (0.4 ms)


def test_bad_tension_settings_name_themselves():
    from taichi_sheets.errors import ConfigError
    with pytest.raises(ConfigError, match="surface_tension.cfl"):
        apply_overrides(SolverParams(), {"surface_tension.cfl": "5"})
    with pytest.raises(ConfigError, match="surface_tension.enabled"):
        apply_overrides(SolverParams(), {"surface_tension.enabled": "sometimes"})


def test_blood_scene_is_a_50_microlitre_drop_with_tension_and_viscosity():
    from taichi_sheets.demos import blood
    sc = load_scene("blood", 3)
    D = sc.params["diameter"]
    assert abs(math.pi / 6 * D ** 3 - 50e-9) <= 0.05 * 50e-9          # 50 µL
    assert 3.9 <= sc.params["impact_speed"] <= math.sqrt(2 * 9.81 * 1.0)  # 1 m, slowed by air drag
    assert blood.impact_speed(3.0) < blood.V_TERMINAL
    assert sc.res * D / sc.size[0] >= 12                                  # ≥ 12 cells across the drop
    sim = Simulation(sc, res=sc.res // 4)
    m0 = sim.p.total_mass()
    for _ in range(2):
        st = sim.step(1e-3)
    assert np.isfinite(st["max_speed"])
    assert abs(sim.p.total_mass() - m0) <= 1e-7 * m0  # insertion and removal: f32 masses, exact to round-off
    # the default grid (12 cells across the drop): tension and viscosity on by their criteria
    from taichi_sheets import viscosity
    dx = sc.size[0] / sc.res
    assert needed(SurfaceTensionParams(), 1060.0, 0.055, 9.81, dx)[0]
    assert viscosity.needed(SolverParams().viscosity, 3.5e-3 / 1060.0, dx, sc.frames / sc.fps)[0]
    with pytest.raises(Exception, match="height"):
        load_scene("blood", 3, {"height": "10"})


@pytest.mark.parametrize("jitter", [0.5, pytest.param(0.0, marks=pytest.mark.xfail(strict=True, reason="a lattice "
                         "has no particle on the planes through the drop's centre and the radial flow never "
                         "carries one across: the seam"))])
def test_a_spreading_blood_drop_has_no_seams_through_its_centre(jitter):
    """Known answer: an axisymmetric lamella has no preferred plane through its axis, so the particles
    within half a cell of the plane z = z_c (along +x, 8–16 cells out, after 2 ms at the default 12 cells
    across the drop) are as many per unit width as those within 4 cells of it. Measured: 0.99 with the
    scene's jittered drop (`scene.jitter=0.5`); 0.43 on a lattice (at 1 ms: 0.42 within a quarter cell,
    0.0 there with the sheet stage off: only its insertions put particles there), the gap that opened
    into seams along the x and z axes and split the stain into quadrants by 16-40 ms (sessions 12-19)."""
    sim = Simulation(load_scene("blood", 3, {"jitter": str(jitter)}))
    sim.step(2e-3)
    x = sim.p.numpy()["x"].astype(float)
    c = 0.5 * np.array(sim.grid.size)
    rz = (x[:, 2] - c[2]) / sim.dx
    band = (x[:, 0] - c[0] > 8 * sim.dx) & (x[:, 0] - c[0] < 16 * sim.dx) & (np.abs(rz) < 4)
    share = np.count_nonzero(np.abs(rz[band]) < 0.5) / np.count_nonzero(band) * 8.0
    print("particles within half a cell of the plane / uniform:", share)
    assert share >= 0.75, share


def test_blood_spurt_scene_pulses_an_arterial_jet_at_a_wall():
    sc = load_scene("blood-spurt", 3)
    jet = sc.emitters[0]
    assert 1.0 <= jet.pulse_hz <= 1.5 and 1.0 <= sc.params["speed"] <= 3.0   # a heartbeat, arterial speeds
    dx = sc.size[0] / sc.res
    assert 2 * jet.radius / dx >= 4                                        # the jet ≥ 4 cells across
    assert sc.solids and sc.frames / sc.fps >= jet.systole / jet.pulse_hz   # a wall; the whole first spurt
    sim = Simulation(sc, res=24)
    assert sim.tension_on and sim.viscous
    for _ in range(3):
        st = sim.step(1 / sc.fps)
    assert st["n_emitted"] > 0 and np.isfinite(st["max_speed"])
    assert st["max_speed"] < 1.5 * sc.params["speed"], st
    for key, val in (("angle", "80"), ("speed", "-1"), ("pulse_hz", "0")):
        with pytest.raises(Exception, match=key + ".*valid range"):
            load_scene("blood-spurt", 3, {key: val})

@pytest.mark.parametrize("cells", [1, 2, 4])
def test_a_free_sheet_retracts_at_the_taylor_culick_speed(cells):
    """Measured: 0.77 / 0.81 / 0.84 of √(2σ/(ρh)) at 1 / 2 / 4 cells thick (the medial-axis rule in
    surface_tension._curvature). Before session 17 a sheet
    one cell thick did not retract at all and one 2 cells thick at 0.36: the level set's ∇·n differenced
    the flip of the normal across the sheet's middle as κ ≈ 1/Δx all along it, so its pressure was
    uniform and only the clamp's difference at the end pulled (the blood lamella flew on to the walls)."""
    from taichi_sheets.validation import sheet_retraction
    r = sheet_retraction(cells, res=80)
    print(r)
    assert 0.7 <= r["ratio"] <= 1.1, r
    assert r["retracted_m"] > 0.5 * r["v_tc"] * 0.02, r   # over its 20 ms (measured 6.3 / 5.5 / 3.7 mm)
    assert r["n_inserted"] <= 0.05 * r["particles"], r   # the sheet stage does not refill it (measured 0)


def test_overdamped_capillary_waves_lift_the_capillary_time_step():
    """surface_tension.viscous_cfl: where μ/√(ρσΔx) ≫ 1 the explicit jump stays stable up to ~μΔx/σ, far
    above Brackbill's limit. A 2D honey-like drop (Oh = 10, 8 cells across): 10× fewer substeps, still
    relaxing monotonically at the small-step run's rate within 10 % (measured 0.524 against 0.561)."""
    import numpy as np
    from taichi_sheets.validation import viscous_drop
    ref = viscous_drop(8, 10.0, dim=2)
    big = viscous_drop(8, 10.0, dim=2, sets={"surface_tension.viscous_cfl": "1"})
    print(ref["rate_ratio"], ref["substeps"], big["rate_ratio"], big["substeps"])
    assert big["substeps"] * 5 <= ref["substeps"]
    assert abs(big["rate_ratio"] / ref["rate_ratio"] - 1.0) <= 0.10
    D = np.array(big["D"])
    assert np.all(np.isfinite(D)) and np.all(np.diff(D) <= 1e-12 * D[0])   # no overshoot, no growth
