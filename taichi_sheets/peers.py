"""Established solvers run beside taichi-sheets on the same case (issue 13): SPlisHSPlasH's DFSPH
(Bender & Koschier 2015) on the nondimensional dam break (2D, or in 3D the slab `slab`·a deep between
two walls, as `validation.dam_break_front(dim=3)` has it), in a subprocess.

Install with `pip install -e ".[peers]"` (pysplishsplash 2.19). Its Linux wheel bundles its own
libGLdispatch, and where the system's libGLX loads too the import segfaults; preloading the system's
`libGLdispatch.so.0` in the subprocess fixes that. The fluid starts three particle radii clear of the
walls (DFSPH's boundary volume maps blow it up when particles start inside the wall's kernel support);
the front is measured from the column's own left edge, so the gap does not count as travel.
"""
from __future__ import annotations

import ctypes.util
import importlib.util
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SPLISHSPLASH = "SPlisHSPlasH 2.19 DFSPH"
_GL_CANDIDATES = ("/usr/lib/x86_64-linux-gnu/libGLdispatch.so.0", "/usr/lib64/libGLdispatch.so.0",
                  "/usr/lib/libGLdispatch.so.0")
_BOX = """v -0.5 -0.5 -0.5\nv 0.5 -0.5 -0.5\nv 0.5 0.5 -0.5\nv -0.5 0.5 -0.5
v -0.5 -0.5 0.5\nv 0.5 -0.5 0.5\nv 0.5 0.5 0.5\nv -0.5 0.5 0.5
f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 4 8 7\nf 4 7 3\nf 1 5 8\nf 1 8 4\nf 2 3 7\nf 2 7 6
"""


def _env() -> dict:
    env = dict(os.environ)
    lib = next((p for p in _GL_CANDIDATES if os.path.exists(p)), None)
    if lib is None:
        name = ctypes.util.find_library("GLdispatch")
        lib = name if name else None
    if lib:
        env["LD_PRELOAD"] = ":".join(x for x in (lib, env.get("LD_PRELOAD", "")) if x)
    return env


def splishsplash_unavailable() -> str | None:
    """None when SPlisHSPlasH imports in a subprocess; else why not, in one line."""
    if importlib.util.find_spec("pysplishsplash") is None:
        return "pysplishsplash is not installed (pip install -e \".[peers]\")"
    r = subprocess.run([sys.executable, "-c", "import pysplishsplash"], env=_env(), capture_output=True,
                       text=True, timeout=120)
    if r.returncode != 0:
        why = "segfaults" if r.returncode in (-11, 139) else f"fails (exit {r.returncode})"
        return f"pysplishsplash {why} on import even with LD_PRELOAD={_env().get('LD_PRELOAD', '')!r}"
    return None


def dam_break_splishsplash(particles_per_a: int, T_values=(1.0, 2.0, 3.0), a: float = 0.146, length: float = 5.0,
                           height: float = 2.2, timeout: float = 1800.0, dim: int = 2, slab: float = 0.5) -> dict:
    """The dam break of `validation.dam_break_front` (column a × 2a, tank length·a × height·a, g = 9.81)
    with DFSPH at `particles_per_a` particles across a; returns the front Z = x_front/a at the
    dimensionless times T = t·√(2g/a) (the first step at or past each) and the wall time of the steps.
    `dim` = 3: the column is `slab`·a deep between walls that stand 3 radii off it, like the others."""
    if dim not in (2, 3):
        raise ValueError(f"dim = {dim}: valid values 2, 3")
    with tempfile.TemporaryDirectory(prefix="taichi-sheets-sph-") as tmp:
        job = dict(n=int(particles_per_a), T=list(T_values), a=a, length=length, height=height, dir=tmp,
                   depth=slab * a if dim == 3 else None)
        r = subprocess.run([sys.executable, "-m", "taichi_sheets.peers", json.dumps(job)], env=_env(),
                           capture_output=True, text=True, timeout=timeout)
        lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
        if r.returncode != 0 or not lines:
            tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["no output"]
            raise RuntimeError(f"SPlisHSPlasH dam break failed (exit {r.returncode}): {tail[0]}")
        out = json.loads(lines[-1])
    out["solver"] = SPLISHSPLASH
    return out


def _run_job(job: dict) -> dict:  # in the subprocess
    import numpy as np
    import pysplishsplash as sph
    a, n, L, H = job["a"], job["n"], job["length"], job["height"]
    r = a / (2 * n)                    # particle radius: n particles across a
    gap = 3 * r                        # DFSPH must start clear of the walls' kernel support
    # (the boundary's volume map resolves the kernel support 4r with a cell of 2r: coarser maps let the
    # wall leak at 50 particles per a and the column explodes)
    d = Path(job["dir"])
    (d / "box.obj").write_text(_BOX)
    ts = math.sqrt(2 * 9.81 / a)
    Ts = sorted(job["T"])
    D = job.get("depth")  # 3D: the liquid's depth; the box is 2 gaps deeper
    zs = (0.5 * (D + 2 * gap), D + 2 * gap, math.ceil((D + 2 * gap) / (2 * r))) if D else (0, 1, 1)
    block_z = (gap, gap + D) if D else (-0.5, 0.5)
    scene = {"Configuration": {"pause": False, "sim2D": D is None, "particleRadius": r, "simulationMethod": 4,
                               "gravitation": [0, -9.81, 0], "cflMethod": 1, "cflFactor": 1,
                               "cflMaxTimeStepSize": 0.005, "boundaryHandlingMethod": 2,
                               "stopAt": Ts[-1] / ts + 1e-6, "enablePartioExport": False,
                               "enableVTKExport": False, "dataExportFPS": 0,
                               "DFSPH": {"minIterations": 2, "maxIterations": 100, "maxError": 0.01,
                                         "maxIterationsV": 100, "maxErrorV": 0.1, "enableDivergenceSolver": True}},
             "Materials": [{"id": "Fluid", "density0": 1000, "viscosityMethod": 0}],
             "RigidBodies": [{"geometryFile": str(d / "box.obj"), "translation": [0.5 * L * a, 0.5 * H * a, zs[0]],
                              "rotationAxis": [1, 0, 0], "rotationAngle": 0, "scale": [L * a, H * a, zs[1]],
                              "isDynamic": False, "isWall": True, "mapInvert": True, "mapThickness": 0.0,
                              "mapResolution": [math.ceil(L * a / (2 * r)), math.ceil(H * a / (2 * r)), zs[2]]}],
             "FluidBlocks": [{"denseMode": 0, "start": [gap, gap, block_z[0]], "end": [gap + a, gap + 2 * a, block_z[1]],
                              "translation": [0, 0, 0], "scale": [1, 1, 1]}]}
    (d / "scene.json").write_text(json.dumps(scene))
    base = sph.Exec.SimulatorBase()
    base.init(useGui=False, outputDir=str(d / "out"), sceneFile=str(d / "scene.json"))
    rec = dict(T=[], Z=[], steps=0, t_first=None, t_last=None, particles=0)

    def step():
        now = time.perf_counter()
        rec["t_first"] = rec["t_first"] or now  # the steps' clock starts at the first (after the setup)
        rec["steps"] += 1
        t = sph.TimeManager.getCurrent().getTime()
        k = len(rec["T"])
        if k < len(Ts) and t >= Ts[k] / ts:
            fluid = sph.Simulation.getCurrent().getFluidModel(0)
            N = fluid.numActiveParticles()
            x = np.array([fluid.getPosition(i)[0] for i in range(N)])
            rec["T"].append(t * ts)
            rec["Z"].append(float((x.max() + r - gap) / a))
            rec["particles"] = int(N)
            rec["t_last"] = time.perf_counter()

    base.setTimeStepCB(step)
    base.run()
    return dict(T=rec["T"], Z=rec["Z"], wall_s=(rec["t_last"] or 0.0) - (rec["t_first"] or 0.0),
                steps=rec["steps"], particles=rec["particles"], particles_per_a=n)


if __name__ == "__main__":
    print(json.dumps(_run_job(json.loads(sys.argv[1]))), flush=True)
