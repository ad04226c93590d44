"""Issue 15's "pressure stage at 64³ ≥ 2× faster than at filing, same tolerance": the drop scene at res 64
stepped 6 frames (the drop in the pool), then 6 profiled substeps; prints and saves the pressure stage's
time and CG iterations per substep.

It imports whichever `taichi_sheets` is on the path, so it also times revisions `bench compare` cannot load
(their APIs predate it): e.g. the code the issue timed,

    git archive 9c636dc | tar -x -C /tmp/old && ln -s ../demos /tmp/old/taichi_sheets/demos
    cd /tmp && PYTHONPATH=/tmp/old python3 /path/to/benchmarks/pressure_stage.py 9c636dc
    cd /tmp && PYTHONPATH=/path/to/checkout python3 /path/to/benchmarks/pressure_stage.py HEAD \\
        adaptive.enabled=false viscosity.enabled=false

(both with the solver's defaults, tol 1e-6; today's run switches off what the old code did not have and
that adds a second projection: the split viscous step). Run them one after the other on an idle machine.
"""
import json
import sys
import time
from pathlib import Path

import numpy as np
from taichi_sheets.backend import init
from taichi_sheets.config import SolverParams, apply_overrides
from taichi_sheets.scenes import load_scene

init("cpu")
from taichi_sheets.solver import Simulation  # noqa: E402  (after init: kernels compile for the chosen arch)

label = sys.argv[1] if len(sys.argv) > 1 else "this"
sets = dict(a.split("=", 1) for a in sys.argv[2:])
sim = Simulation(load_scene("drop", 3), apply_overrides(SolverParams(), sets), res=64)
for _ in range(6):
    sim.step(1.0 / 48)
dt = 0.5 * sim.dt_limit()
sim.substep(dt)  # a kernel variant the frames did not need compiles here, untimed
sim.profile = True
ms, its = [], []
for _ in range(6):
    for k in sim.timers:
        sim.timers[k] = 0.0
    sim.substep(dt)
    ms.append(1e3 * sim.timers["pressure"])
    its.append(int(sim.pressure.last["iters"]))
res = {"benchmark": "pressure_stage", "label": label, "sets": sets, "scene": "drop", "res": 64, "t_s": sim.t,
       "particles": int(sim.p.n), "pressure_ms": ms, "cg_iters": its, "median_ms": float(np.median(ms)),
       "date": time.strftime("%Y-%m-%d %H:%M:%S")}
print(f"{label}: drop 64³ at t = {sim.t:.3f} s, {sim.p.n} particles: pressure stage median "
      f"{res['median_ms']:.1f} ms ({', '.join(f'{m:.0f}' for m in ms)}), CG iterations {its}")
out = Path(__file__).resolve().parent / "results" / f"pressure_stage_drop_64_{label}.json"
out.write_text(json.dumps(res, indent=1))
print(f"results: {out}")
