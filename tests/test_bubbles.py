"""Small air bubbles carried by the liquid (SPEC §12)."""
import numpy as np
import pytest

from taichi_sheets.bubbles import BUBBLE, rise_speed
from taichi_sheets.config import SolverParams, apply_overrides
from taichi_sheets.errors import ConfigError
from taichi_sheets.materials import WATER, Liquid
from taichi_sheets.particles import DEAD
from taichi_sheets.scene import Bubbles, LiquidBody, Scene
from taichi_sheets.shapes import Box
from taichi_sheets.solver import Simulation

L = 0.02


def _tank(material, radius, count=20, lo=0.1, hi=0.3):
    # tension off: it does not act on the bubbles, and its capillary limit would take 4x the substeps
    sc = Scene("tank", 2, (L, L), liquids=[LiquidBody(Box((0, 0), (L, 0.75 * L)))],
               bubbles=[Bubbles(Box((0.3 * L, lo * L), (0.7 * L, hi * L)), count, radius)], material=material,
               frames=10, fps=10)
    return Simulation(sc, apply_overrides(SolverParams(), {"surface_tension.enabled": "false"}), res=32)


def _bubbles(sim):
    d = sim.p.numpy()
    b = ((d["flags"] & BUBBLE) != 0) & ((d["flags"] & DEAD) == 0)
    return d["x"][b], d


def test_a_bubble_in_honey_rises_at_the_hadamard_rybczynski_speed():
    honey = Liquid("honey", 1420.0, 2.0, 0.055)
    r = 5e-4
    sim = _tank(honey, r)
    U = rise_speed(r, 1420.0, 2.0, 0.055, 9.81)
    assert U == pytest.approx(1420.0 * 9.81 * r * r / (3 * 2.0))        # Re = 2ρUr/μ ≪ 1: the viscous law
    m0 = sim.p.total_mass()
    for _ in range(3):
        sim.step(0.1)                                                    # let the tank settle
    x0, _ = _bubbles(sim)
    t0 = sim.t
    for _ in range(5):
        st = sim.step(0.1)
    x1, d = _bubbles(sim)
    assert len(x1) == len(x0) == 20 and st["n_bubbles"] == 20
    rise = (x1[:, 1].mean() - x0[:, 1].mean()) / (sim.t - t0)
    assert abs(rise / U - 1) <= 0.10, (rise, U)                        # measured 1.002
    drift = np.abs(np.sort(x1[:, 0]) - np.sort(x0[:, 0])).max()     # the sort reorders them: compare sets
    assert drift < 0.1 * U * (sim.t - t0), drift                      # straight up: the honey is still
    assert sim.p.total_mass() == m0                                      # bubbles carry no liquid mass
    assert np.all(d["m"][(d["flags"] & BUBBLE) != 0] == 0)


def test_bubbles_in_water_rise_fast_and_leave_at_the_surface():
    sim = _tank(WATER, 5e-4, lo=0.6, hi=0.7)  # just below the surface (at 0.75 L)
    assert rise_speed(5e-4, 1000.0, 1e-3, 0.0728, 9.81) < 0.5   # capped at Mendelson's speed, not ρgr²/3μ = 0.8 m/s
    n0, m0 = sim.p.n, sim.p.total_mass()
    for _ in range(6):
        st = sim.step(0.02)
    assert st["n_bubbles"] == 0 and st["n_bubbles_left"] == 20
    assert sim.p.n == n0 - 20 and sim.p.total_mass() == m0


def test_bad_bubbles_name_themselves():
    with pytest.raises(ConfigError, match="radius"):
        Scene("t", 2, (L, L), liquids=[LiquidBody(Box((0, 0), (L, L)))],
              bubbles=[Bubbles(Box((0, 0), (L, L)), 5, 0.5)]).validate()
    with pytest.raises(ConfigError, match="count"):
        Scene("t", 2, (L, L), liquids=[LiquidBody(Box((0, 0), (L, L)))],
              bubbles=[Bubbles(Box((0, 0), (L, L)), -1, 1e-4)]).validate()
