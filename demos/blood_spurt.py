"""An arterial spurt: blood pulses from a 2 mm wound at arterial speeds and strikes a wall at an angle,
spreading into a thin sheet that runs along the wall, throws droplets off its edge and drains down
(SPEC §10; blood 1060 kg/m³, 3.5 mPa·s, 0.055 N/m: tension and the viscous solve both act, with a
no-slip floor and wall).

The beat: `pulse_hz` (1.2 Hz, 72/min) with a systolic spurt over 35 % of each beat, its speed
rising and falling as sin² to the peak `speed` (2 m/s; arterial bleeding 1-3 m/s) and a diastolic
flow of 10 % of the peak between spurts. The jet leaves the nozzle slightly upwards and meets a
vertical wall `distance` away whose normal is `angle` (30°) from the jet. At the peak the jet's
Weber number ρU²d/σ ≈ 150 and its Reynolds number ρUd/μ ≈ 1200: the sheet on the wall is
inertial, its rim tension-bound.

Defaults: 64 cells across the 3 cm domain (the jet 4.3 cells across), 36 frames at 120 fps (0.3 s:
the first spurt). The sheet on the wall soon thins below two cells. The drag on films thinner than a cell
(viscosity._film_drag) acts on this slanted collider too since session 17 (on the flat stretches of its
staircase), as on the floor, and tension acts on sheets under 2 cells (the medial-axis κ rule): the sheet on
the wall and the pool on the floor now hold together where they broke into fragments (docs/images: re-rendered
in session 17; 891 s with pictures beside other runs, 71 k particles at the end); its edge still throws
droplets rather than gathering into a bounded rim."""
import math

from taichi_sheets.materials import BLOOD
from taichi_sheets.scene import Nozzle, Scene, Solid
from taichi_sheets.shapes import Plane

SUMMARY = "arterial blood spurts from a 2 mm wound at 1.2 Hz, 2 m/s, and strikes a wall at 30 degrees"


def build(dim: int = 3, speed: float = 2.0, pulse_hz: float = 1.2, angle: float = 30.0, nozzle: float = 0.002,
          distance: float = 0.02) -> Scene:
    """Peak jet `speed` (m/s), beat `pulse_hz` (Hz), the wall normal's `angle` from the jet (degrees),
    the `nozzle` diameter (m) and its `distance` to the wall along the jet (m)."""
    checks = (("speed", speed, 0.1, 10.0, "m/s"), ("pulse_hz", pulse_hz, 0.2, 5.0, "Hz"),
              ("angle", angle, 0.0, 75.0, "degrees"), ("nozzle", nozzle, 2e-4, 0.01, "m"),
              ("distance", distance, 0.005, 0.1, "m"))
    for name, v, lo, hi, unit in checks:
        if not (math.isfinite(v) and lo <= v <= hi):
            raise ValueError(f"{name} = {v} is out of range: valid range [{lo:g}, {hi:g}] {unit}")
    W = distance + 0.01
    H = 0.02 * W / 0.03
    x0 = 0.003
    y0 = 0.6 * H
    lift = math.radians(8.0)  # the jet leaves slightly upwards
    v = (speed * math.cos(lift), speed * math.sin(lift))
    a = math.radians(angle)
    wall_x = x0 + distance
    if dim == 2:
        size, c, vel = (W, H), (x0, y0), v
        wall = Plane((wall_x, 0.0), (-math.cos(a), -math.sin(a)))
    else:
        Dz = 0.75 * W
        size, c, vel = (W, H, Dz), (x0, y0, 0.5 * Dz), (v[0], v[1], 0.0)
        wall = Plane((wall_x, 0.0, 0.5 * Dz), (-math.cos(a), 0.0, -math.sin(a)))
    jet = Nozzle(c, vel, 0.5 * nozzle, pulse_hz=pulse_hz, systole=0.35, diastole=0.1)
    return Scene("blood-spurt", dim, size, emitters=[jet], solids=[Solid(wall)], material=BLOOD, res=64,
                 frames=36, fps=120.0, description=SUMMARY,
                 params=dict(speed=speed, pulse_hz=pulse_hz, angle=angle, nozzle=nozzle, distance=distance,
                             weber=BLOOD.density * speed ** 2 * nozzle / BLOOD.surface_tension,
                             reynolds=BLOOD.density * speed * nozzle / BLOOD.viscosity),
                 camera=dict())
