"""Benchmarks: speed against error on the dam break, and a per-stage breakdown of a 3D substep.
Results go to JSON under benchmarks/results/ with a printed table (and a PNG plot when matplotlib,
the `bench` extra, is installed)."""
from __future__ import annotations

import json
import platform
import time
from pathlib import Path

from . import __version__, backend


def _machine(arch: str) -> dict:
    import os
    return {"arch": arch, "cpu_count": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version(), "version": __version__,
            "date": time.strftime("%Y-%m-%d %H:%M:%S")}


def dam_break(out: Path, quick: bool, arch: str) -> dict:
    from .validation import dam_break_front, front_errors
    levels = (8, 16) if quick else (8, 16, 24, 32)
    dam_break_front(8, T_values=(0.5,))  # compile every kernel before timing
    rows = []
    for n in levels:
        r = dam_break_front(n)
        e = front_errors(r)
        rows.append(dict(cells_per_a=n, particles=r["particles"], cells=r["cells"], wall_s=r["wall_s"],
                         sim_s=r["sim_s"], substeps=r["substeps"],
                         wall_per_sim_s=r["wall_s"] / r["sim_s"],
                         particle_substeps_per_s=r["particles"] * r["substeps"] / r["wall_s"],
                         T=r["T"], Z=r["Z"], err_ref=e["err_ref"], dev_exp=e["dev_exp"],
                         max_abs_err_ref=max(abs(v) for v in e["err_ref"])))
    res = {"benchmark": "dam_break_2d", "machine": _machine(arch), "rows": rows,
           "reference": "shared/reference/dam_break_sph_reference.csv (PySPH EDAC); experiment: Martin & Moyce 1952"}
    print(f"\n2D dam break (a × 2a column, 5a tank), front Z = x/a at T = t·sqrt(2g/a); backend {arch}")
    print(f"{'cells/a':>7} {'particles':>9} {'wall s/sim s':>12} {'p-substeps/s':>12}  "
          f"{'err vs SPH at T=1,2,3':>24}  {'vs Martin&Moyce T=1,2,3':>26}")
    for r in rows:
        pick = [r["T"].index(t) for t in (1.0, 2.0, 3.0)]
        er = " ".join(f"{100 * r['err_ref'][i]:+6.1f}%" for i in pick)
        ex = " ".join(f"{100 * r['dev_exp'][i]:+6.1f}%" for i in pick)
        print(f"{r['cells_per_a']:>7} {r['particles']:>9} {r['wall_per_sim_s']:>12.2f} "
              f"{r['particle_substeps_per_s']:>12.3g}  {er:>24}  {ex:>26}")
    out.mkdir(parents=True, exist_ok=True)
    (out / "dam_break.json").write_text(json.dumps(res, indent=2) + "\n")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(5.5, 4))
        ax.loglog([r["wall_per_sim_s"] for r in rows], [100 * r["max_abs_err_ref"] for r in rows], "o-")
        for r in rows:
            ax.annotate(f"{r['cells_per_a']} cells/a", (r["wall_per_sim_s"], 100 * r["max_abs_err_ref"]))
        ax.set_xlabel("wall seconds per simulated second")
        ax.set_ylabel("max front error vs SPH reference, T∈[1,3] (%)")
        ax.set_title(f"2D dam break, taichi-sheets {__version__} ({arch})")
        fig.tight_layout()
        fig.savefig(out / "dam_break.png", dpi=120)
        print(f"plot: {out / 'dam_break.png'}")
    except ImportError:
        print("(install the `bench` extra, matplotlib, for the plot)")
    print(f"results: {out / 'dam_break.json'}")
    return res


def breakdown(out: Path, res_cells: int, arch: str, substeps: int = 5) -> dict:
    """Per-stage wall time of one 3D substep: the `drop` scene at res³ cells."""
    import taichi as ti

    from .density import Density
    from .scenes import load_scene
    from .solver import Simulation
    scene = load_scene("drop", 3)
    sim = Simulation(scene, res=res_cells)
    sim.step(0.01)  # compile and settle
    sim.profile = True
    for k in sim.timers:
        sim.timers[k] = 0.0
    dt = 0.5 * sim.dt_limit()
    t0 = time.perf_counter()
    for _ in range(substeps):
        sim.substep(dt)
    ti.sync()
    total = (time.perf_counter() - t0) / substeps
    stages = {k: v / substeps for k, v in sim.timers.items()}
    dens = Density(3, sim.dx)
    dens.compute(sim.p, sim.cells_sort, sim.grid)
    ti.sync()
    t1 = time.perf_counter()
    dens.compute(sim.p, sim.cells_sort, sim.grid)
    ti.sync()
    stages_extra = {"density_eq12 (not in the substep yet; sheets will use it)": time.perf_counter() - t1}
    res = {"benchmark": "substep_breakdown_3d", "machine": _machine(arch), "scene": "drop", "cells": list(sim.cells),
           "particles": sim.p.n, "substep_s": total, "stages_s": stages, "extra_s": stages_extra,
           "cg_iters": sim.pressure.last["iters"]}
    print(f"\n3D substep breakdown: drop scene, {sim.cells} cells, {sim.p.n} particles, backend {arch}")
    for k, v in sorted(stages.items(), key=lambda kv: -kv[1]):
        print(f"  {k:12s} {1000 * v:9.1f} ms  {100 * v / total:5.1f} %")
    print(f"  {'total':12s} {1000 * total:9.1f} ms   (CG iterations in the last solve: {res['cg_iters']})")
    for k, v in stages_extra.items():
        print(f"  {k}: {1000 * v:.1f} ms")
    out.mkdir(parents=True, exist_ok=True)
    (out / f"breakdown_3d_{arch}.json").write_text(json.dumps(res, indent=2) + "\n")
    print(f"results: {out / f'breakdown_3d_{arch}.json'}")
    return res


def main(args) -> None:
    arch = backend.init(args.arch)
    out = Path(args.out)
    if args.what == "dam-break":
        dam_break(out, args.quick, arch)
    else:
        breakdown(out, args.res, arch)
