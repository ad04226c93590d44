"""Thick honey poured from a nozzle onto a plate (the domain's floor): a viscous rope falls a few
centimetres, piles up, buckles and coils (SPEC §11).

Defaults: 50 Pa·s (honey at ~14 °C), a 4 mm nozzle, 0.63 mL/s (5 cm/s at the nozzle), a 4 cm fall onto
the floor of a 2 cm wide domain. ν = μ/ρ ≈ 0.035 m²/s, so the rope's length scale (ν²/g)^(1/3) ≈ 5 cm is
about the fall height: viscous forces carry the rope most of the way (the viscous-to-gravitational
range of Ribe 2004, where ropes coil at a few Hz, SPEC §11). Steady coiling lays the rope down at
its own speed, Ω·R = U₁. The nozzle holds the liquid in its mouth (the rope hangs from it), the floor is
no-slip; surface tension is on too (grid Bond number ≈ 0.2) and its capillary limit sets the substep.
At the default 48 cells across the 4.6 cm height the nozzle is 4.2 cells across.

The rope buckles by ~1 s and coils on its pile. The scene uses the coupled Stokes solve
(`viscosity.coupling=stokes`: MINRES on the velocity–pressure saddle point), which balances the rope's viscous
normal stress against σκ at its surface as one condition (Larionov et al. 2017 find decoupled schemes fail to
coil). Its emitted particles are jittered by 0.1·d0 (`jitter`, drawn from `--seed`): the nozzle's lattice disc in
the square domain is mirror-symmetric, a fold keeps a mirror plane and a coil does not, and without the jitter
every run, at res 48 and 64, warm- or cold-started, folded in the domain's diagonal plane (roundness ≤ 0.5,
≤ 0.65 of a turn; the split step, `--set viscosity.coupling=split`, folded too). Measured with
`validation.coil_from_cache` from frame 24 (1 s) to 48, seeds 0 / 1 (session 14): at res 48 Ω = 12.5 / 14.4 rad/s,
R = 5.6 / 5.6 mm, U₁ = 0.068 m/s, Ω·R/U₁ = 1.03 / 1.18 over 1.9 / 2.3 turns, circling (from frame 36: 1.14 /
1.30); at res 64 Ω = 12.9 / 13.6 rad/s, R = 5.4 / 5.1 mm, Ω·R/U₁ = 1.02 / 1.03 over 2.1 / 2.2 turns (from frame
36: 1.22 / 1.24): the coil tightens and speeds up as the pile grows. Air is entrained where the rope lays
itself onto the pile (`entrain`, a look parameter): ~60 bubbles of 0.4 mm by 2 s. The grid's capillary waves are overdamped (μ/√(ρσΔx) ≈ 180), so the
scene lifts the capillary limit (`solver`); `run honey` takes 4 min 29 s here (2-core CPU, with
pictures; 62 MINRES iterations a substep). A thicker 1 cm rope of 150 Pa·s falling 4.5 cm stays a column and only piles up.
"""
import math

from taichi_sheets.materials import HONEY, Liquid
from taichi_sheets.scene import Bubbles, Nozzle, Scene
from taichi_sheets.shapes import Box

SUMMARY = "honey (50 Pa·s) poured from a 4 mm nozzle falls 4 cm onto a plate, buckles and coils"


def build(dim: int = 3, viscosity: float = 50.0, nozzle: float = 0.004, flow: float = 6.3e-7, fall: float = 0.04,
          width: float = 0.02, pour_time: float = 10.0, bubble_radius: float = 4e-4, entrain: float = 0.5) -> Scene:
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
                 res=48, frames=48, fps=24.0, description=SUMMARY,
                 params=dict(viscosity=viscosity, nozzle=nozzle, flow=flow, fall=fall, width=width,
                             pour_time=pour_time, nozzle_speed=speed, bubble_radius=bubble_radius,
                             entrain=entrain),
                 camera=dict(nozzle=True),
                 # honey's grid-scale capillary waves are overdamped (μ/√(ρσΔx) ≈ 180): the explicit
                 # jump is stable up to μΔx/σ ≈ 0.9 s, far above Brackbill's 1.9 ms (22 substeps a frame)
                 # the coupled Stokes solve (the split step folds the rope); emitted particles jittered by
                 # 0.1·d0 from --seed: with the nozzle's mirror-symmetric lattice every run folded (docstring)
                 solver={"surface_tension.viscous_cfl": "1", "viscosity.coupling": "stokes", "jitter": "0.1"})
