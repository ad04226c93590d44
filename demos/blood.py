"""A 50 µL drop of blood (4.6 mm) hits a floor after falling from `height` and spreads into a stain:
a thin lamella with a rim, spines along its edge and satellite droplets, then recoil and settling
(SPEC §10). Blood is Newtonian at impact shear rates (1060 kg/m³, 3.5 mPa·s, 0.055 N/m), so surface
tension and the viscous solve (no-slip floor) both act: at the default 12 cells across the drop the
grid Bond number ρgΔx²/σ is 0.03 and the grid Fourier number of viscosity ν·T/Δx² is ~0.7.

The fall itself is not simulated: the drop starts just above the floor with the speed of a fall from
`height` slowed by air drag (terminal speed of a 4.6 mm drop ≈ 8.5 m/s: v = v_t·√(1 − e^(−2gh/v_t²))).
Impact Weber and Reynolds numbers at 1 m: We = ρv²D/σ ≈ 1500, Re = ρvD/μ ≈ 5800 (v ≈ 4.1 m/s) (a splashing
impact on a smooth floor; the lamella should reach ~0.9·We^¼ ≈ 5.6 D, Clanet et al. 2004).

The lamella thins below a cell within 2 ms (0.17 mm from 4 ms on, under half a cell), where the floor's
drag on a film thinner than a cell holds it (wall stress 3μū/h: viscosity._film_drag). Measured at the
defaults (res 120): the stain's radius (98th percentile of the particles' distance from the axis) peaks
at 2.56 D at 7 ms, D_max/D0 = 5.1, against 4.79 from Laan et al. 2014's fit to blood drops (+7 %) and
5.6 from Clanet et al. 2004 (−9 %), then recoils to 2.10 D by 37 ms (session 20; on a lattice 2.54 / 2.13 D).
Without the film drag the lamella slid on to the walls (5 D) by 5 ms.
The drop's particles start jittered (`jitter`, 0.5 d0): on a lattice no particle lies on the planes x = x_c
and z = z_c (its rows straddle them) and the radial flow never carries one across, so the stain opened seams
along them that tension split into quadrants by 16–40 ms (jitter 0.1 and an impact 0.3 cells off the grid
planes, tried in session 17, leave those planes empty too). Jittered, the stain stays one piece to 40 ms
(one connected component at 40 ms; on the lattice 36, the largest 99.4 % of the particles). Still missing: contact-line physics (the
floor wets neutrally)."""
import math

from taichi_sheets.materials import BLOOD
from taichi_sheets.scene import LiquidBody, Scene
from taichi_sheets.shapes import Sphere

SUMMARY = "a 50 µL blood drop (4.6 mm) falls from 1 m onto a floor and spreads into a stain 5 drop diameters across"
V_TERMINAL = 8.5  # m/s, a 4.6 mm drop of blood in air


def impact_speed(height: float) -> float:
    """Speed after falling `height` m with quadratic air drag (terminal speed V_TERMINAL)."""
    return V_TERMINAL * math.sqrt(1.0 - math.exp(-2.0 * 9.81 * height / V_TERMINAL ** 2))


def build(dim: int = 3, diameter: float = 0.0046, height: float = 1.0, width: float = 10.0,
          depth: float = 1.6, jitter: float = 0.5) -> Scene:
    """Drop `diameter` (m) after a fall of `height` (m, 0.05-3); domain `width` × `depth` drop
    diameters (the lamella spreads to ~0.9·We^¼ ≈ 5.6 diameters, Clanet et al. 2004); `jitter` (d0,
    0–0.5) of the drop's seeded particles (`LiquidBody.jitter`: a lattice opens seams along the planes
    through the impact point)."""
    if not 0.05 <= height <= 3.0:
        raise ValueError(f"height = {height} m is out of range: valid range [0.05, 3] m")
    D = diameter
    W, H = width * D, depth * D
    v = impact_speed(height)
    yc = 0.5 * D + 0.05 * D
    if dim == 2:
        size, c, vel = (W, H), (0.5 * W, yc), (0.0, -v)
    else:
        size, c, vel = (W, H, W), (0.5 * W, yc, 0.5 * W), (0.0, -v, 0.0)
    return Scene("blood", dim, size, liquids=[LiquidBody(Sphere(c, 0.5 * D), vel, jitter=jitter)], material=BLOOD,
                 res=120, frames=40, fps=1000.0, description=SUMMARY,
                 params=dict(diameter=diameter, height=height, width=width, depth=depth, jitter=jitter, impact_speed=v),
                 camera=dict())
