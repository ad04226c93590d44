"""Thick honey poured from a nozzle onto a plate (the domain's floor): a viscous rope falls a few
centimetres, piles up, buckles and coils (SPEC §11).

Defaults: 50 Pa·s (honey at ~14 °C), a 4 mm nozzle, 0.63 mL/s (5 cm/s at the nozzle), a 4 cm fall onto
the floor of a 3 cm wide domain. ν = μ/ρ ≈ 0.035 m²/s, so the rope's length scale (ν²/g)^(1/3) ≈ 5 cm is
about the fall height: viscous forces carry the rope most of the way (the viscous-to-gravitational
range of Ribe 2004, where ropes coil at a few Hz, SPEC §11). Steady coiling lays the rope down at
its own speed, Ω·R = U₁. The nozzle holds the liquid in its mouth (the rope hangs from it), the floor is
no-slip; surface tension is on too (grid Bond number ≈ 0.1) and its capillary limit sets the substep.
At the default 64 cells across the 4.6 cm height the nozzle is 5.6 cells across (the rope thins to ~4.8 at
the bottom).

The rope buckles by ~1 s and coils on its pile. The scene uses the coupled Stokes solve
(`viscosity.coupling=stokes`: MINRES on the velocity–pressure saddle point), which balances the rope's viscous
normal stress against σκ at its surface as one condition (Larionov et al. 2017 find decoupled schemes fail to
coil). Its emitted particles are jittered by 0.1·d0 (`jitter`, drawn from `--seed`): the nozzle's lattice disc in
the square domain is mirror-symmetric, a fold keeps a mirror plane and a coil does not, and without the jitter
every run folded in the domain's diagonal plane (session 14). The rope first piles straight up into a
short tower (to ~0.9 s) that then topples as a whole, throwing the laying point 7–11 mm off the axis: in the
2 cm domain of sessions 13–16 it struck the side wall (within 0.2 mm of it from frame 24 on, in every run
looked at) and the pile stayed against it, so whether the rope then coiled or folded along the wall's normal
turned on small changes (session 16: the sub-cell film drag, or a κ rule at sheets' medial axes, each made
seed 0 fold, 0.1–0.3 turns). In 3 cm the walls are 15 mm away and the rope coils with both on. Measured with
`validation.coil_from_cache` from frame 24 (1 s) to 48 on session 20's code (cells reading ρ ≥ ½ count as
liquid, grid._classify): seeds 0 / 1 / 2 all circle, Ω = −14.5 / −13.2 / 14.6 rad/s, R = 5.0 mm,
U₁ = 65–69 mm/s, Ω·R/U₁ = 1.16 / 1.03 / 1.19 over 2.3 / 2.1 / 2.3 turns (the laying point's own speed over U₁, which needs no
centre: 1.07 / 1.13 / 1.14). Session 18's final code: 1.21 / (seed 1 meandered, 1.0 turn) / 1.07; before its last
round-off changes 1.08 / 1.07 / 1.17; session 17's 1.08 / 0.83 / 1.22. From
frame 36 the ratio is 1.2–1.5, the coil tightening on its growing pile. Without the film drag
(seed 0) 1.15 over 2.3 turns. The ropes stay round on the pile: 50 Pa·s honey 4 mm deep spreads as a gravity current
at ~ρgh³/(μL) ≈ 2 mm/s. Until session 15 the position correction's springs relaxed the particles' lattice
strain (an elastic force the liquid does not have; an overdamped drop relaxed 1.42× too fast), which spread
the pile into a flat ring and helped the rope coil at res 48; with the springs scaled by the cell Reynolds
number (1e-3 here: `correction.reynolds_limited`) a rope 3.5 cells across at the bottom (res 48) piled into a
folded tower (seed 0: 0.45 turns) or laid one loose loop (seed 1: 1.0 turn, Ω·R/U₁ 0.61), hence res 64. Air
is entrained where the rope lays itself onto the pile (`entrain`, a look parameter). The grid's capillary
waves are overdamped (μ/√(ρσΔx) ≈ 210), so the scene lifts the capillary limit (`solver`); `run honey` took
9 min 34 s with pictures in session 18 (538 s simulating, 64 MINRES iterations a substep, 64 bubbles entrained);
15 min 36 s in session 17 (891 s simulating) before the coupled solve's launches were fused and its loops kept to
the unknowns (`bench compare --scene honey --rev 5461bbc`: see benchmarks/README.md). A thicker 1 cm rope of 150 Pa·s falling 4.5 cm stays a column and
only piles up.
"""
import math

from taichi_sheets.materials import HONEY, Liquid
from taichi_sheets.scene import Bubbles, Nozzle, Scene
from taichi_sheets.shapes import Box

SUMMARY = "honey (50 Pa·s) poured from a 4 mm nozzle falls 4 cm onto a plate, buckles and coils"


def build(dim: int = 3, viscosity: float = 50.0, nozzle: float = 0.004, flow: float = 6.3e-7, fall: float = 0.04,
          width: float = 0.03, pour_time: float = 10.0, bubble_radius: float = 4e-4, entrain: float = 0.5) -> Scene:
    """Honey `viscosity` (Pa·s), `nozzle` diameter (m), `flow` rate (m³/s), the `fall` from nozzle to
    plate (m), the domain `width` (m), pouring for `pour_time` s; air bubbles of `bubble_radius` (m)
    trapped where the rope lays itself onto its pile, `entrain` the share of the squeezed-out air that stays."""
    if not 0 < nozzle < width:
        raise ValueError(f"nozzle = {nozzle} m is out of range: valid range (0, width = {width}) m")
    if not flow > 0:
        raise ValueError(f"flow = {flow} m³/s is out of range: valid range (0, inf) m³/s")
    speed = flow / (math.pi * (0.5 * nozzle) ** 2)
    H = fall + 1.5 * nozzle
    mat = Liquid("honey", HONEY.density, viscosity, HONEY.surface_tension, HONEY.color)
    if dim == 2:
        size, c, v = (width, H), (0.5 * width, fall + 0.25 * nozzle), (0.0, -speed)
    else:
        size, c, v = (width, H, width), (0.5 * width, fall + 0.25 * nozzle, 0.5 * width), (0.0, -speed, 0.0)
    bubbles = [Bubbles(Box((0.0,) * dim, size), 0, bubble_radius, entrain)] if entrain > 0 else []
    return Scene("honey", dim, size, emitters=[Nozzle(c, v, 0.5 * nozzle, 0.0, pour_time)], material=mat,
                 bubbles=bubbles,
                 res=64, frames=48, fps=24.0, description=SUMMARY,
                 params=dict(viscosity=viscosity, nozzle=nozzle, flow=flow, fall=fall, width=width,
                             pour_time=pour_time, nozzle_speed=speed, bubble_radius=bubble_radius,
                             entrain=entrain),
                 camera=dict(nozzle=True),
                 # honey's grid-scale capillary waves are overdamped (μ/√(ρσΔx) ≈ 210): the explicit
                 # jump is stable up to μΔx/σ ≈ 0.65 s, far above Brackbill's 1.2 ms (34 substeps a frame)
                 # the coupled Stokes solve (the split step folds the rope); emitted particles jittered by
                 # 0.1·d0 from --seed: with the nozzle's mirror-symmetric lattice every run folded (docstring).
                 solver={"surface_tension.viscous_cfl": "1", "viscosity.coupling": "stokes", "jitter": "0.1"})
