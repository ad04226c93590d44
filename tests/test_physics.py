"""Whole-solver checks against analytic solutions and published references."""
import math

import numpy as np
import pytest

from taichi_sheets.config import SolverParams, apply_overrides
from taichi_sheets.scene import LiquidBody, Nozzle, Scene
from taichi_sheets.scenes import load_scene
from taichi_sheets.shapes import Box, Sphere
from taichi_sheets.solver import Simulation
from taichi_sheets.validation import dam_break_front, front_errors, standing_wave


@pytest.mark.parametrize("dim,res", [(2, 32), (3, 16)])
def test_hydrostatic_tank_stays_at_rest(dim, res):
    scene = load_scene("hydrostatic", dim)
    sim = Simulation(scene, res=res)
    H = scene.params["depth"]
    for _ in range(20):
        st = sim.step(0.1)  # 2 s simulated
    V0 = sim.pressure.V0
    # measured 6.8e-8 m/s (2D) and 1.9e-7 (3D), volume 5e-9 and 3e-10: ~10x that (the old 1e-3·√(gH) =
    # 2.2e-3 m/s caught nothing short of a blow-up)
    assert st["max_speed"] <= 2e-6, (st["max_speed"], math.sqrt(9.81 * H))
    assert abs(st["volume"] - V0) / V0 <= 1e-7


def test_a_tank_at_rest_stays_at_rest_for_a_minute_of_large_steps():
    """The volume controller once integrated a resting tank's round-off (x ~ 1e-7) until it drove
    the tank to 8.5e-5 m/s by t = 20 s and 0.8 m/s by 50 s (issue 13: `--fps 0.01`); its dead band keeps it out."""
    sim = Simulation(load_scene("hydrostatic", 2), res=16)
    st = sim.step(20.0)  # one long frame: 500 substeps at the gravity limit
    assert st["max_speed"] < 1e-5, st["max_speed"]  # measured 1.9e-6 m/s (as without control); was 8.5e-5


@pytest.mark.parametrize("dim,res,fill", [(2, 24, 1.0), (2, 24, 0.95), (3, 12, 1.0), (3, 12, 0.97)])
def test_a_closed_tank_full_or_nearly_full_of_moving_liquid_finishes(dim, res, fill):
    """Issue 13: a full closed tank blew up at 1e7 m/s in 0.03 s, a 95 % full one at 4e5 m/s. A liquid
    that touches no air cannot change its volume (the projection's Neumann problem needs a zero-mean
    target), and a nearly full one can only through its few surface cells."""
    L = 0.2
    v = (2.0, 0.6, 0.0)[:dim]
    box = Box((0.0,) * dim, (L,) * (dim - 1) + (fill * L,))
    sim = Simulation(Scene("full", dim, (L,) * dim, liquids=[LiquidBody(box, v)]), res=res)
    m0 = sim.p.numpy()["m"].sum()
    top = 0.0
    for _ in range(12):
        st = sim.step(1 / 24)  # 0.5 s: the liquid slams into the walls and sloshes
        top = max(top, st["max_speed"])
    assert top < 4.0, top  # measured 0.8-2.1 m/s; without the guards a blow-up
    assert sim.p.numpy()["m"].sum() == m0
    if fill < 1.0:  # (a full tank's Σ min(ρ, 1) reads low wherever particles bunch: not a volume)
        # measured 0.4 % (2D, 95 %); 4.3 % (3D, 97 %: sealed most substeps, so the controller rests)
        assert abs(st["volume"] / sim.pressure.V0 - 1.0) < 0.06


@pytest.mark.parametrize("dim,advection", [(2, "trapezoid"), (3, "trapezoid"), (2, "leapfrog")])
def test_free_fall_follows_half_g_t_squared(dim, advection):
    """Both time integrations are exact in free fall (the leapfrog because its first kick is half a
    substep and each kick spans half of two substeps; kicks of a whole substep overshoot by g·dt·t/2)."""
    c = (0.5, 0.8, 0.5)[:dim]
    scene = Scene("blob", dim, (1.0,) * dim, liquids=[LiquidBody(Sphere(c, 0.08))])
    sim = Simulation(scene, SolverParams(advection=advection), res=32 if dim == 2 else 24)
    y0 = sim.p.numpy()["x"][:, 1].mean()
    for _ in range(6):
        sim.step(0.05)  # 0.3 s: falls 0.44 m, still clear of the floor
        drop = y0 - sim.p.numpy()["x"][:, 1].mean()
        expect = 0.5 * 9.81 * sim.t ** 2
        assert abs(drop - expect) <= 0.01 * expect, (sim.t, drop, expect)


def test_mass_is_conserved_to_round_off_with_emission():
    scene = Scene("jet", 2, (1.0, 1.0), liquids=[LiquidBody(Box((0.0, 0.0), (1.0, 0.2)))],
                  emitters=[Nozzle((0.1, 0.6), (2.0, 0.0), 0.05, 0.0, 0.2)])
    sim = Simulation(scene, res=32)
    m0 = sim.p.total_mass()
    for _ in range(8):
        st = sim.step(0.05)
    assert st["n_emitted"] > 0
    assert sim.p.total_mass() == m0 + st["n_emitted"]  # unit masses: exact in f64
    # the nozzle releases |v|·t·width/d0² particles per unit time
    expect = 2.0 * 0.2 * (2 * 0.05) / sim.d0 ** 2
    assert abs(st["n_emitted"] - expect) <= 0.1 * expect, (st["n_emitted"], expect)



def test_a_pulsed_nozzle_beats_and_releases_the_beats_volume():
    """An artery's beat (Nozzle.pulse_hz): sin² spurts over the systole, the diastolic flow between.
    Released over one beat: |v|·width·∫w dt with ∫w = systole·(d + (1 − d)/2) + (1 − systole)·d."""
    jet = Nozzle((0.1, 0.6), (2.0, 0.0), 0.05, pulse_hz=2.0, systole=0.4, diastole=0.1)
    assert jet.factor(0.0) == pytest.approx(0.1)
    assert jet.factor(0.1) == pytest.approx(1.0)             # the peak at half the systole (0.2 s of 0.5)
    assert jet.factor(0.3) == pytest.approx(0.1)             # diastole
    assert jet.factor(0.6) == pytest.approx(jet.factor(0.1))  # the next beat
    scene = Scene("beat", 2, (1.0, 1.0), emitters=[jet], frames=10, fps=20)
    sim = Simulation(scene, res=32)
    for _ in range(10):
        n = sim.step(0.05)["n_emitted"]  # cumulative, over one beat
    w_mean = 0.4 * (0.1 + 0.45) + 0.6 * 0.1
    disc = len(sim.sources[0].disc)                           # lattice points across the nozzle
    expect = disc * 2.0 * w_mean * 0.5 / sim.d0               # layers released × particles per layer
    assert abs(n - expect) <= disc + 0.02 * expect, (n, expect)  # within the one layer still in the pipe
    for bad in (dict(pulse_hz=-1.0), dict(systole=0.0), dict(diastole=1.5)):
        with pytest.raises(Exception, match=next(iter(bad)) + ".*valid range"):
            Nozzle((0.1, 0.6), (2.0, 0.0), 0.05, **bad)

def test_a_jittered_nozzle_breaks_the_lattices_symmetry_and_repeats_per_seed():
    """`jitter`: emitted particles leave the lattice by ≤ jitter·d0 per axis, the same for the same seed
    and layer (so a resumed run repeats), different for another seed; jitter 0 is the mirror-symmetric lattice."""
    from taichi_sheets.emitters import NozzleSource
    jet = Nozzle((0.5, 0.5, 0.5), (0.0, -1.0, 0.0), 0.1)
    d0 = 0.01

    def layers(jitter, seed, start=0):
        src = NozzleSource(jet, d0, jitter, seed)
        src.layers = start
        return src.emit(0.0, 3.5 * d0)[0]  # three layers

    lattice = layers(0.0, 0)
    mirror = lattice.copy()
    mirror[:, 0] = 1.0 - mirror[:, 0]                     # x → −x about the nozzle's axis
    assert np.allclose(np.sort(mirror, 0), np.sort(lattice, 0))
    a, b = layers(0.2, 0), layers(0.2, 1)
    assert np.abs(a - lattice).max() <= 0.2 * d0 and np.abs(a - lattice).max() > 0.1 * d0
    assert np.array_equal(a, layers(0.2, 0)) and not np.array_equal(a, b)
    n = len(lattice) // 3
    assert np.array_equal(layers(0.2, 0, start=1)[:n] - lattice[:n], a[n:2 * n] - lattice[n:2 * n])


@pytest.mark.parametrize("cfl,advection,transfer", [(1.0, "trapezoid", "flip"), (2.0, "trapezoid", "flip"),
                                                    (3.0, "trapezoid", "flip"), (1.0, "leapfrog", "flip"),
                                                    (3.0, "leapfrog", "flip"), (2.0, "leapfrog", "apic")])
def test_dam_break_front_matches_reference_and_leads_experiment(cfl, advection, transfer):
    """At T = 3 the liquid's volume (Σ min(ρ, 1)) has drifted by −0.09 / −0.32 / −0.65 % at CFL 1 / 2 / 3
    (issue 15's bound: 1 % at CFL ≤ 3), front within 2.9 / 3.1 / 3.8 % of the reference. Before the
    classification counted cells with ρ ≥ ½ as liquid (grid._classify) CFL 3 lost 4.1 % (and CFL 5 10.4 %,
    now 2.1 %): cells along the floor that FLIP's shear left nearly empty became air, p = 0, and the liquid
    packed into them. The leapfrog: front 1.9 / 2.1 / 2.2 %, volume −0.10 / −0.17 / −0.71 % (was −2.1 / −7.1 %
    at CFL 2 / 3, the same voids); with APIC (`transfer=apic`) front 2.7 / 1.9 / 1.9 %, volume −0.08 /
    −0.20 / −0.51 % (the trapezoid with APIC: front 5.7 % ahead at CFL 1, outside the bound)."""
    r = dam_break_front(16, params=SolverParams(cfl=cfl, advection=advection, transfer=transfer))
    e = front_errors(r)
    print("dam break Z", r["Z"], "vs SPH", e["z_ref"], "errors", e["err_ref"], "vs experiment", e["dev_exp"],
          "volume", r["volume_change"])
    assert max(abs(v) for v in e["err_ref"]) <= 0.05
    assert min(e["dev_exp"]) > 0.0  # frictionless solvers run ahead of Martin & Moyce
    assert abs(r["volume_change"]) <= (0.003 if cfl == 1.0 else 0.01), r["volume_change"]


def test_a_standing_wave_sloshes_at_the_linear_theory_period():
    """The gravest sloshing mode of a 10 cm tank of water 3 cm deep, 4 mm high (a/H = 0.13), 32 cells
    along it: ω² = gk·tanh(kH) (period 0.417 s). Measured: period 1.6 % long, the particle reader sees the
    4.00 mm it was given as 3.97 mm, the first half period's kinetic energy 0.95× the wave's ¼ρga²LW. The
    solver ADDS energy to a calm wave: the last half period's kinetic energy is 1.16× the first's over 1.5
    periods (other density-correction settings 1.14–1.24: the measure is noisy at ±0.05). It was 1.34× before
    the density correction, when the interior's density fell from 1 to 0.935 (the PI volume controller read
    FLIP's dense skin under the surface, counted as min(ρ, 1), as lost volume and inflated the liquid);
    1.10× with no controller, which then let 3.3 % of the volume go. The volume now changes by −0.11 %
    (−1.2 % before). The physics wants ≤ 1 (water's ν takes 0.2 % a second off this mode)."""
    r = standing_wave(32, periods=1.5)
    print({k: v for k, v in r.items() if k not in ("t", "a", "ke")})
    assert abs(r["amplitude_read_m"] / r["amplitude_m"] - 1.0) < 0.02, r
    assert abs(r["period_error"]) <= 0.03, r
    assert 0.75 <= r["ke_first_half_j"] / r["wave_energy_j"] <= 1.1, r
    assert r["energy_ratio"] <= 1.3, r
    assert abs(r["volume_change"]) <= 0.005, r


def test_the_leapfrog_keeps_a_standing_waves_energy_and_volume_and_the_trapezoid_does_not():
    """The same sloshing mode as above with the bare FLIP solver (no volume controller, no density or
    position correction, no sheets): the trapezoid (½(u_old + u_new), the default) has step matrix
    determinant 1 + (ω·dt)²/2 and moves particles with the P2G field: measured KE ×1.253 in 1.5 periods
    and −3.85 % of the volume; the leapfrog (`advection=leapfrog`) 0.930 and −0.36 %, and with the
    default controllers 0.953, period −0.3 % (trapezoid 1.140, +1.5 %), volume −0.02 %. (With the
    leapfrog but the surface of a thin liquid cell left at the air cell's centre, θ = 1: 0.33.)"""
    bare = {"pressure.density_correction": "0", "pressure.volume_correction": "false",
            "correction.enabled": "false", "sheets.enabled": "false"}
    trap = standing_wave(32, periods=1.5, sets=bare)
    leap = standing_wave(32, periods=1.5, sets={**bare, "advection": "leapfrog"})
    full = standing_wave(32, periods=1.5, sets={"advection": "leapfrog"})
    for r in (trap, leap, full):
        print({k: v for k, v in r.items() if k not in ("t", "a", "ke")})
    assert trap["energy_ratio"] > 1.15 and trap["volume_change"] < -0.02, trap      # the defect, measured
    assert 0.88 <= leap["energy_ratio"] <= 1.05 and abs(leap["volume_change"]) <= 0.006, leap
    assert 0.9 <= full["energy_ratio"] <= 1.05 and abs(full["volume_change"]) <= 0.001, full
    assert abs(full["period_error"]) <= 0.01, full
    apic = standing_wave(32, periods=1.5, sets={"advection": "leapfrog", "transfer": "apic"})
    print(apic)  # measured 0.983, period −0.6 %, volume −0.02 % (APIC with the trapezoid: 1.47, the gain unhidden)
    assert 0.95 <= apic["energy_ratio"] <= 1.05 and abs(apic["volume_change"]) <= 0.001, apic
    assert abs(apic["period_error"]) <= 0.01, apic


def test_same_seed_reproduces_bit_for_bit():
    def run():
        scene = load_scene("dam-break", 2)
        sim = Simulation(scene, SolverParams(jitter=0.2), res=32, seed=7)
        for _ in range(3):
            sim.step(0.02)
        return sim.p.numpy()["x"]
    assert np.array_equal(run(), run())


def test_absurd_speed_is_a_blow_up_with_a_hint():
    from taichi_sheets.errors import SimulationError
    scene = load_scene("dam-break", 2)
    sim = Simulation(scene, SolverParams(max_speed=5.0), res=32)
    d = sim.p.numpy()
    d["v"][0] = np.nan
    sim.p.load(d)
    with pytest.raises(SimulationError, match="NaN"):
        sim.step(0.02)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("strength", [1.0, 0.0])
def test_a_crowded_block_of_particles_spreads_back_to_rest_density(dim, strength):
    """The density correction (pressure.density_correction): a resting pool without gravity whose middle is
    squeezed to 0.8 of its width on every axis (ρ ≈ 1.56 in 2D, 1.95 in 3D) spreads back to ρ ≤ 1 + 3 % within
    12 substeps, by moving particles only: every velocity stays exactly 0 (the volume controller and surface
    tension are off, so no pressure acts), mass is untouched, and Σ min(ρ, 1) returns to its start. Off
    (strength 0) the clump stays."""
    L = 0.1
    box = Box((0.0,) * dim, (L,) * (dim - 1) + (0.5 * L,))
    prm = apply_overrides(SolverParams(), {"gravity": "0", "pressure.volume_correction": "false",
                                           "pressure.density_correction": str(strength), "sheets.enabled": "false",
                                           "correction.enabled": "false", "surface_tension.enabled": "false"})
    sim = Simulation(Scene("squeezed", dim, (L,) * dim, liquids=[LiquidBody(box)]), prm, res=16)
    x = sim.p.x.to_numpy()[: sim.p.n]
    c = np.array([0.5 * L] * (dim - 1) + [0.25 * L])
    inner = np.all(np.abs(x - c) < 0.15 * L, axis=1)
    x[inner] = c + 0.8 * (x[inner] - c)
    sim.p.x.from_numpy(np.concatenate([x, sim.p.x.to_numpy()[sim.p.n:]]))
    m0 = sim.p.numpy()["m"].sum()
    sim.substep(1e-3)
    V0, peak0 = sim.pressure.volume(), float(sim.grid.rho.to_numpy().max())
    for _ in range(11):
        sim.substep(1e-3)
    sim.substep(1e-3)
    peak, V = float(sim.grid.rho.to_numpy().max()), sim.pressure.volume()
    d = sim.p.numpy()
    print(dim, strength, "peak density", peak0, "->", peak, "volume", V0, "->", V)
    assert peak0 > 1.4
    assert np.all(d["v"] == 0.0) and d["m"].sum() == m0
    if strength > 0:
        assert peak <= 1.03, peak  # measured 1.0055 (2D), 1.0098 (3D)
        # the pool's volume again: −0.12 %, −0.10 % (was −4 %, −1.7 % squeezed)
        assert abs(V / (0.5 * L ** dim) - 1.0) < 0.005, V
    else:
        assert peak > 1.4


def test_a_bodys_own_jitter_moves_only_its_particles():
    """`LiquidBody.jitter` (the crown's and blood's drops) offsets that body's seeded particles by up to
    ±jitter·d0 per axis and leaves the others on the lattice; out of [0, 0.5] it is refused by name."""
    from taichi_sheets.errors import ConfigError
    from taichi_sheets.solver import seed_particles
    L, res = 1.0, 16
    d0 = 0.5 * L / res
    scene = Scene("two", 2, (L, L), liquids=[LiquidBody(Box((0.0, 0.0), (L, 0.25))),
                                             LiquidBody(Sphere((0.5, 0.6), 0.2), jitter=0.5)])
    x, _, _ = seed_particles(scene, L / res, (res, res), 0.0, np.random.default_rng(0))
    off = np.abs((x / d0 - 0.5) - np.round(x / d0 - 0.5)) * d0   # distance from the lattice, per axis
    film = x[:, 1] < 0.25
    assert np.all(off[film] < 1e-9)
    assert off[~film].max() > 0.4 * d0 and off[~film].max() <= 0.5 * d0 + 1e-9
    x2, _, _ = seed_particles(scene, L / res, (res, res), 0.0, np.random.default_rng(0))
    assert np.array_equal(x, x2)
    bad = Scene("bad", 2, (L, L), liquids=[LiquidBody(Sphere((0.5, 0.5), 0.2), jitter=0.7)])
    with pytest.raises(ConfigError, match=r"jitter = 0.7 is out of range: valid range \[0, 0.5\]"):
        bad.validate()
