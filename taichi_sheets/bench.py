"""Benchmarks: speed against error on the dam break, and a per-stage breakdown of a 3D substep.
Results go to JSON under benchmarks/results/ with a printed table (and a PNG plot when matplotlib,
the `bench` extra, is installed)."""
from __future__ import annotations

import json
import math
import platform

import numpy as np
import time
from pathlib import Path

from . import __version__, backend


def _save(out: Path, name: str, res: dict) -> Path:
    """One benchmark's results as benchmarks/results-style JSON (out/name); prints where."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / name
    path.write_text(json.dumps(res, indent=2) + "\n")
    print(f"results: {path}")
    return path


def _machine(arch: str) -> dict:
    import os
    return {"arch": arch, "cpu_count": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version(), "version": __version__,
            "date": time.strftime("%Y-%m-%d %H:%M:%S")}


def _profiled_substeps(sim, dt: float, n: int) -> tuple[list, list]:
    """Run n substeps of dt with stage timers on; each substep's wall time and its stage times."""
    import taichi as ti
    sim.profile = True
    totals, rows = [], []
    for _ in range(n):
        before = dict(sim.timers)
        ti.sync()
        t0 = time.perf_counter()
        sim.substep(dt)
        ti.sync()
        totals.append(time.perf_counter() - t0)
        rows.append({k: sim.timers[k] - before[k] for k in sim.timers})
    return totals, rows


def dam_break(out: Path, quick: bool, arch: str, peers: bool = False, dim: int = 2) -> dict:
    """Speed against front error of the dam break (2D, or the 3D slab 0.5a deep of `dam_break_front`), with
    `peers` SPlisHSPlasH's DFSPH on the same case; `dam_break.json` (3D: `dam_break_3d.json`) and a plot."""
    from .validation import dam_break_front, front_errors
    if dim not in (2, 3):
        raise ValueError(f"--dim {dim}: valid values 2, 3")
    if dim == 2:
        levels = (8, 16) if quick else (8, 16, 24, 32)
        sph_levels = (20, 30) if quick else (20, 30, 40, 50)
    else:  # 0.5a deep: 4 cells per a is a slab 2 cells deep
        levels = (4, 8) if quick else (4, 8, 12)
        sph_levels = (20, 30) if quick else (20, 30, 40)
    tag = "" if dim == 2 else "_3d"
    # compile every kernel before timing: the whole run (to T = 0.5 only, the 3D slab's first row compiled the
    # splash's kernels inside its timing: 1.28 s where a warm run takes 0.23)
    dam_break_front(levels[0], dim=dim)
    rows = []
    for n in levels:
        r = dam_break_front(n, dim=dim)
        e = front_errors(r)
        rows.append(dict(cells_per_a=n, particles=r["particles"], cells=r["cells"], wall_s=r["wall_s"],
                         sim_s=r["sim_s"], substeps=r["substeps"],
                         wall_per_sim_s=r["wall_s"] / r["sim_s"],
                         particle_substeps_per_s=r["particles"] * r["substeps"] / r["wall_s"],
                         T=r["T"], Z=r["Z"], err_ref=e["err_ref"], dev_exp=e["dev_exp"],
                         max_abs_err_ref=max(abs(v) for v in e["err_ref"])))
    res = {"benchmark": f"dam_break_{dim}d", "machine": _machine(arch), "rows": rows,
           "reference": "taichi_sheets/reference/dam_break_sph_reference.csv (PySPH EDAC); experiment: Martin & Moyce 1952"}
    peer_rows = []
    if peers:  # the same nondimensional dam break with SPlisHSPlasH's DFSPH, in a subprocess (peers.py)
        from .peers import SPLISHSPLASH, dam_break_splishsplash, splishsplash_unavailable
        why = splishsplash_unavailable()
        if why:
            print(f"--peers: {SPLISHSPLASH} skipped: {why}")
            res["peers"] = [dict(solver=SPLISHSPLASH, skipped=why, rows=[])]
        else:
            for n in sph_levels:
                r = dam_break_splishsplash(n, dim=dim)
                e = front_errors(r)
                sim_s = r["T"][-1] / math.sqrt(2 * 9.81 / 0.146)
                peer_rows.append(dict(particles_per_a=n, particles=r["particles"], wall_s=r["wall_s"], sim_s=sim_s,
                                      steps=r["steps"], wall_per_sim_s=r["wall_s"] / sim_s, T=r["T"], Z=r["Z"],
                                      err_ref=e["err_ref"], dev_exp=e["dev_exp"],
                                      max_abs_err_ref=max(abs(v) for v in e["err_ref"])))
            res["peers"] = [dict(solver=SPLISHSPLASH, rows=peer_rows)]
    print(f"\n{dim}D dam break (a × 2a column, 5a tank{'' if dim == 2 else ', a slab 0.5a deep'}), front Z = x/a at "
          f"T = t·sqrt(2g/a); backend {arch}")
    print(f"{'cells/a':>7} {'particles':>9} {'wall s/sim s':>12} {'p-substeps/s':>12}  "
          f"{'err vs SPH at T=1,2,3':>24}  {'vs Martin&Moyce T=1,2,3':>26}")
    for r in rows:
        pick = [r["T"].index(t) for t in (1.0, 2.0, 3.0)]
        er = " ".join(f"{100 * r['err_ref'][i]:+6.1f}%" for i in pick)
        ex = " ".join(f"{100 * r['dev_exp'][i]:+6.1f}%" for i in pick)
        print(f"{r['cells_per_a']:>7} {r['particles']:>9} {r['wall_per_sim_s']:>12.2f} "
              f"{r['particle_substeps_per_s']:>12.3g}  {er:>24}  {ex:>26}")
    for r in peer_rows:
        er = " ".join(f"{100 * v:+6.1f}%" for v in r["err_ref"])
        ex = " ".join(f"{100 * v:+6.1f}%" for v in r["dev_exp"])
        print(f"{'DFSPH':>5}{r['particles_per_a']:>2} {r['particles']:>9} {r['wall_per_sim_s']:>12.2f} "
              f"{r['particles'] * r['steps'] / r['wall_s']:>12.3g}  {er:>24}  {ex:>26}")
    if peer_rows:
        print(f"(DFSPHn: {res['peers'][0]['solver']} at n particles across a, T ≈ 1, 2, 3 at its first step past each)")
    out.mkdir(parents=True, exist_ok=True)
    (out / f"dam_break{tag}.json").write_text(json.dumps(res, indent=2) + "\n")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(5.5, 4))
        ax.loglog([r["wall_per_sim_s"] for r in rows], [100 * r["max_abs_err_ref"] for r in rows], "o-",
                  label="taichi-sheets")
        for r in rows:
            ax.annotate(f"{r['cells_per_a']} cells/a", (r["wall_per_sim_s"], 100 * r["max_abs_err_ref"]))
        if peer_rows:
            ax.loglog([r["wall_per_sim_s"] for r in peer_rows], [100 * r["max_abs_err_ref"] for r in peer_rows], "s--",
                      label=res["peers"][0]["solver"])
            for r in peer_rows:
                ax.annotate(f"{r['particles_per_a']}/a", (r["wall_per_sim_s"], 100 * r["max_abs_err_ref"]))
            ax.legend(fontsize=8)
        ax.set_xlabel("wall seconds per simulated second")
        ax.set_ylabel("max front error vs SPH reference, T∈[1,3] (%)")
        ax.set_title(f"{dim}D dam break, taichi-sheets {__version__} ({arch})")
        fig.tight_layout()
        fig.savefig(out / f"dam_break{tag}.png", dpi=120)
        print(f"plot: {out / f'dam_break{tag}.png'}")
    except ImportError:
        print("(install the `bench` extra, matplotlib, for the plot)")
    print(f"results: {out / f'dam_break{tag}.json'}")
    return res


def breakdown(out: Path, res_cells: int, arch: str, substeps: int = 12, scene_name: str = "drop",
              settle: float | None = None) -> dict:
    """Per-stage wall time of 3D substeps of a scene at `res` cells across (the drop after it has
    hit the pool; the crown 4 ms after impact, when its wall is up; honey after 1 s of pouring, its rope
    on a pile: the viscous solve's cost against the pressure solve's). This machine is shared and
    noisy (a substep now and then takes 1.5x as long, all stages alike), so each substep's stages
    are kept: the table gives means and medians, and the thin-sheet share both as the ratio of the
    means and as the median of the per-substep ratios."""
    import taichi as ti

    from .density import Density
    from .grid import LIQUID
    from .scenes import load_scene
    from .solver import Simulation
    from .config import SolverParams, apply_overrides
    scene = load_scene(scene_name, 3)
    sim = Simulation(scene, apply_overrides(SolverParams(), scene.solver), res=res_cells)  # as `run` does
    if settle is None:  # simulated seconds before the timed substeps
        settle = {"drop": 0.01, "honey": 1.0}.get(scene_name, 4.0 / scene.fps)  # honey: a rope on its pile
    for _ in range(max(1, int(round(settle * scene.fps)))):                # compile and settle
        sim.step(settle / max(1, int(round(settle * scene.fps))))
    # one untimed profiled substep first: a kernel variant the settling frames did not need compiles there
    # (the crown at res 32: P2G's mean over 12 substeps read 57 ms against a median of 6.7 without it)
    _profiled_substeps(sim, 0.5 * sim.dt_limit(), 1)
    totals, rows = _profiled_substeps(sim, 0.5 * sim.dt_limit(), substeps)
    totals = np.array(totals)
    per = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    stages = {k: float(v.mean()) for k, v in per.items()}
    medians = {k: float(np.median(v)) for k, v in per.items()}
    sheet = sum(per[k] for k in SHEET_STAGES if k in per)
    dens = Density(3, sim.dx)
    dens.compute(sim.p, sim.cells_sort, sim.grid)
    ti.sync()
    t1 = time.perf_counter()
    dens.compute(sim.p, sim.cells_sort, sim.grid)
    ti.sync()
    stages_extra = {"density_eq12 gathered for every particle (reference; the sheet stage skips the interior)":
                    time.perf_counter() - t1}
    ratio, floor = None, None
    if sim.stokes is not None and sim.viscosity is not None and sim.viscosity.active:
        # issue 11's yardstick: the coupled solve against the projection alone on this grid (the split
        # step's first half; the coupled solve replaces it), median of 3, from the last substep's u
        dt, u0, ts = 0.5 * sim.dt_limit(), sim.grid.u.to_numpy(), []
        for _ in range(3):
            sim.grid.u.from_numpy(u0)
            ti.sync()
            t1 = time.perf_counter()
            sim.pressure.project(dt, control=False)
            ti.sync()
            ts.append(time.perf_counter() - t1)
        stages_extra["pressure projection alone on this grid (no viscosity; what the coupled solve replaces)"] = \
            float(np.median(ts))
        ratio = medians["viscosity"] / float(np.median(ts))
        # what the ratio is made of: unknowns × iterations × cost per unknown and iteration, each solve's
        # (the unknowns and iterations of the last solve of each kind, the times the ratio's own medians)
        st = sim.stokes
        n_liq = int((sim.grid.ctype.to_numpy() == LIQUID).sum())
        n_stokes = int((st.minv.to_numpy() > 0).sum()) + int((st.pmask.to_numpy() > 0).sum()) \
            if st is not None else None
        p_its, v_its = sim.pressure.last["iters"], sim.viscosity.last["iters"]
        floor = {"projection_unknowns": n_liq, "projection_iters": p_its,
                 "projection_us_per_unknown_iter": 1e6 * float(np.median(ts)) / max(n_liq * p_its, 1)}
        if n_stokes is not None:
            floor.update(coupled_unknowns=n_stokes, coupled_iters=v_its,
                         coupled_us_per_unknown_iter=1e6 * medians["viscosity"] / max(n_stokes * v_its, 1))
    total = float(totals.mean())
    res = {"benchmark": "substep_breakdown_3d", "machine": _machine(arch), "scene": scene_name, "cells": list(sim.cells),
           "particles": sim.p.n, "substeps": substeps, "substep_s": total, "substep_median_s": float(np.median(totals)),
           "substep_all_s": totals.tolist(), "stages_s": stages, "stages_median_s": medians, "extra_s": stages_extra,
           "cg_iters": sim.pressure.last["iters"],
           "visc_iters": sim.viscosity.last["iters"] if sim.viscosity is not None else None,
           "viscous_over_pressure": ratio, "viscous_over_pressure_parts": floor,
           "sheet_stages_share": float(sheet.mean() / total),
           "sheet_stages_share_median": float(np.median(sheet / totals))}
    print(f"\n3D substep breakdown: {scene_name} scene, {sim.cells} cells, {sim.p.n} particles, backend {arch}, "
          f"{substeps} substeps")
    print(f"  {'stage':12s} {'mean ms':>9s} {'share':>7s} {'median ms':>10s}")
    for k, v in sorted(stages.items(), key=lambda kv: -kv[1]):
        print(f"  {k:12s} {1000 * v:9.1f} {100 * v / total:6.1f} % {1000 * medians[k]:10.1f}")
    print(f"  {'total':12s} {1000 * total:9.1f} {'':8s} {1000 * res['substep_median_s']:10.1f}   "
          f"(CG iterations in the last solve: {res['cg_iters']} pressure"
          + (f", {res['visc_iters']} viscous)" if res["visc_iters"] is not None else ")"))
    print(f"  thin-sheet stages ({', '.join(SHEET_STAGES)}): {1000 * sheet.mean():.1f} ms = "
          f"{100 * res['sheet_stages_share']:.1f} % of the substep (median of the per-substep shares: "
          f"{100 * res['sheet_stages_share_median']:.1f} %)")
    for k, v in stages_extra.items():
        print(f"  {k}: {1000 * v:.1f} ms")
    if ratio is not None:
        print(f"  the coupled viscous solve (median) / the projection alone: {ratio:.1f}x (issue 11's target: 2x)")
        if "coupled_unknowns" in floor:
            nu, ni = floor["coupled_unknowns"], floor["coupled_iters"]
            cu, pu = floor["coupled_us_per_unknown_iter"], floor["projection_us_per_unknown_iter"]
            print(f"    = {nu / max(n_liq, 1):.1f}x the unknowns ({nu} velocities and pressures vs {n_liq} liquid "
                  f"cells) x {ni / max(p_its, 1):.1f}x the iterations ({ni} MINRES vs {p_its} CG) x "
                  f"{cu / max(pu, 1e-12):.2f}x the cost per unknown and iteration ({cu:.2f} vs {pu:.2f} us)")
    _save(out, f"breakdown_3d_{scene_name}_{res_cells}_{arch}.json", res)
    return res


CONFIGS = {  # the three comparisons of the thin-sheet method, same scene and seed
    "plain FLIP": {"sheets.enabled": "false", "correction.enabled": "false"},
    "insertion": {"sheets.enabled": "true", "correction.enabled": "false"},
    "insertion+correction": {"sheets.enabled": "true", "correction.enabled": "true"},
}
SHEET_STAGES = ("anisotropy", "sheets", "correction", "resort")


def _run_config(scene, params, res, frames, seed, metric=None):
    import numpy as np

    from .solver import Simulation
    sim = Simulation(scene, params, res=res, seed=seed)
    sim.step(1.0 / scene.fps)  # the first frame compiles; time the rest
    sim.profile = True
    for k in sim.timers:
        sim.timers[k] = 0.0
    sub0 = sim.counters["substeps"]
    rows = []
    for f in range(1, frames):
        st = sim.step(1.0 / scene.fps)
        d = sim.p.numpy()
        kg = sim.particle_mass_kg
        total = float(np.sum(d["m"].astype(np.float64))) * kg
        expected = (float(sim.counters["emitted"]) + float(sim._initial_mass)) * kg
        rows.append(dict(frame=st["frame"], time=st["time"], n_particles=st["n_particles"], n_thin=st["n_thin"],
                         n_inserted=st["n_inserted"], n_removed=st["n_removed"], mass_kg=total,
                         mass_drift=(total - expected) / expected if expected else 0.0,
                         coverage=metric(sim, d) if metric else None))
    n_sub = sim.counters["substeps"] - sub0
    stages = {k: v / n_sub for k, v in sim.timers.items()}
    return rows, stages, n_sub


def _sheet_metric(scene):
    """Coverage of the plate plane from 1.2 plate radii out to 0.4 of the domain width by the
    particles between a tenth of the height (above the puddle on the floor) and half a jet
    diameter over the plate (below the falling jet): the sheet seen from above."""
    from .validation import sheet_coverage
    W = scene.size[0]
    Dj = scene.params["jet_diameter"]
    r_plate = 0.5 * scene.params["plate"] * Dj
    c = [0.5 * W, scene.params["plate_top"], 0.5 * W][: scene.dim]

    def metric(sim, d):
        band = (0.1 * scene.size[1], scene.params["plate_top"] + 0.5 * Dj)
        return sheet_coverage(d["x"], sim.d0, c, 1.2 * r_plate, 0.4 * W, band=band)
    return metric


def sheets(out: Path, res_cells: int, frames: int, arch: str, seed: int = 0, scene_name: str = "sheet") -> dict:
    """The three configurations on one scene: sheet coverage over time, particle counts, mass drift
    and the wall time of each stage."""
    from .config import SolverParams, apply_overrides
    from .scenes import load_scene
    # the jet stops at 24 ms, so the second half shows the unsupported sheet breaking up
    scene = load_scene(scene_name, 3, {"jet_time": "0.024"} if scene_name == "sheet" else None)
    metric = _sheet_metric(scene) if scene_name == "sheet" else None
    results = {}
    for name, sets in CONFIGS.items():
        t0 = time.perf_counter()
        rows, stages, n_sub = _run_config(scene, apply_overrides(SolverParams(), sets), res_cells, frames, seed, metric)
        results[name] = dict(frames=rows, stages_s=stages, substeps=n_sub, wall_s=time.perf_counter() - t0)
        print(f"  ran {name}: {time.perf_counter() - t0:.1f} s")
    res = {"benchmark": f"sheets_{scene_name}", "machine": _machine(arch), "scene": scene_name, "res": res_cells,
           "seed": seed, "configs": CONFIGS, "results": results}
    print(f"\n{scene_name} scene, res {res_cells}, seed {seed}, backend {arch}")
    head = f"{'t (ms)':>7}" + "".join(f" | {n[:20]:>20s} cov  n" for n in CONFIGS)
    print(head)
    for i in range(frames - 1):
        line = f"{1000 * results['plain FLIP']['frames'][i]['time']:7.1f}"
        for n in CONFIGS:
            r = results[n]["frames"][i]
            cov = f"{r['coverage']:.3f}" if r["coverage"] is not None else "  -  "
            line += f" | {cov:>20s} {r['n_particles']:>6d}"
        print(line)
    print(f"\n{'config':22s} {'ms/substep':>10} {'sheet stages':>12} {'share':>6} {'max |mass drift|':>16}")
    for n, r in results.items():
        tot = sum(r["stages_s"].values())
        sh = sum(r["stages_s"].get(k, 0.0) for k in SHEET_STAGES)
        drift = max(abs(f["mass_drift"]) for f in r["frames"])
        print(f"{n:22s} {1000 * tot:10.1f} {1000 * sh:12.1f} {100 * sh / tot:5.1f}% {drift:16.2e}")
        print("   " + ", ".join(f"{k} {1000 * v:.1f}" for k, v in sorted(r["stages_s"].items(), key=lambda kv: -kv[1])
                                if v > 0))
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"sheets_{scene_name}_{res_cells}.json"
    path.write_text(json.dumps(res, indent=2) + "\n")
    if metric:
        try:
            import matplotlib
            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
            fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
            for n, r in results.items():
                t = [1000 * f["time"] for f in r["frames"]]
                a1.plot(t, [f["coverage"] for f in r["frames"]], "o-", ms=3, label=n)
                a2.plot(t, [f["n_particles"] for f in r["frames"]], "o-", ms=3, label=n)
            jt = scene.params.get("jet_time")
            for a in (a1, a2):
                if jt and 1000 * jt < t[-1]:
                    a.axvline(1000 * jt, color="gray", ls="--", lw=1)
                a.set_xlabel("time (ms)")
                a.legend()
            a1.set_ylabel("sheet coverage of the plate plane")
            a2.set_ylabel("particles")
            fig.suptitle(f"{scene_name} scene, res {res_cells}, taichi-sheets {__version__} ({arch})")
            fig.tight_layout()
            fig.savefig(out / f"sheets_{scene_name}_{res_cells}.png", dpi=110)
            print(f"plot: {out / f'sheets_{scene_name}_{res_cells}.png'}")
        except ImportError:
            print("(install the `bench` extra, matplotlib, for the plot)")
    print(f"results: {path}")
    return res


def render(out: Path, arch: str, levels=(24, 32, 48), spp: int = 16) -> dict:
    """Seconds per frame for surface reconstruction (field), meshing and ray-traced images at
    640×360 and 1280×720 (`spp` samples per pixel, the scene's glass tank), against particle count
    (the `drop` scene, 6 frames in)."""
    import taichi as ti

    from .render import optics_for, preset, render_field
    from .scenes import load_scene
    from .solver import Simulation
    from .surface import reconstruct
    scene = load_scene("drop", 3)
    tank = scene.camera.get("tank", "none")
    rows = []
    for k, res in enumerate(levels):
        sim = Simulation(scene, res=res)
        for _ in range(6):
            sim.step(1.0 / scene.fps)
        x = sim.p.numpy()["x"].astype(float)
        if k == 0:  # compile every kernel once
            s0, f0, _ = reconstruct(x, sim.dx, sim.grid.size)
            render_field(f0, s0.origin, s0.h, s0.level, sim.grid.size, preset(sim.grid.size, scene.camera),
                         optics_for("water"), 64, 36, 1, tank=tank)
        t0 = time.perf_counter()
        surf, f, _ = reconstruct(x, sim.dx, sim.grid.size, mesh=False)
        ti.sync()
        t_field = time.perf_counter() - t0
        t0 = time.perf_counter()
        m = surf.mesh(f)
        t_mesh = time.perf_counter() - t0
        row = dict(res=res, particles=len(x), field_nodes=int(np.prod(f.shape)), field_s=t_field, mesh_s=t_mesh,
                   faces=0 if m is None else len(m.faces))
        for w, h in ((640, 360), (1280, 720)):
            t0 = time.perf_counter()
            render_field(f, surf.origin, surf.h, surf.level, sim.grid.size,
                         preset(sim.grid.size, scene.camera, aspect=w / h), optics_for("water"), w, h, spp, tank=tank)
            row[f"render_{w}x{h}_s"] = time.perf_counter() - t0
        rows.append(row)
    res = {"benchmark": "surface_and_render", "machine": _machine(arch), "scene": "drop", "spp": spp, "tank": tank,
           "rows": rows}
    print(f"\nSurface + render seconds per frame (drop scene, {spp} samples/pixel, backend {arch})")
    print(f"{'res':>4} {'particles':>9} {'field nodes':>11} {'field s':>8} {'mesh s':>7} {'faces':>8} "
          f"{'640x360 s':>9} {'1280x720 s':>10}")
    for r in rows:
        print(f"{r['res']:>4} {r['particles']:>9} {r['field_nodes']:>11} {r['field_s']:>8.2f} {r['mesh_s']:>7.2f} "
              f"{r['faces']:>8} {r['render_640x360_s']:>9.2f} {r['render_1280x720_s']:>10.2f}")
    _save(out, f"render_{arch}.json", res)
    return res


def adaptive(out: Path, res_cells: int, arch: str, frames: int | None = None, substeps: int = 8,
             scene_name: str = "drop") -> dict:
    """Adaptive sampling (SPEC §3) against none on one scene: both simulations step the same frames in
    one process, then their substeps alternate (ABBA: both see the same machine). Reported: particles
    per level, mass, the substep's stages, and how far the two surfaces are apart (mean distance of
    each mesh's vertices to the other mesh, in Δx; the issue's bound is 0.5)."""
    import trimesh

    from .adaptive import unit_points
    from .config import SolverParams, apply_overrides
    from .scenes import load_scene
    from .solver import Simulation
    from .surface import Reconstructor
    scene = load_scene(scene_name, 3)
    base = apply_overrides(SolverParams(), scene.solver)
    sims = {k: Simulation(scene, apply_overrides(base, {"adaptive.enabled": v}), res=res_cells)  # whatever the scene's default
            for k, v in (("off", "false"), ("on", "true"))}
    frames = int(frames if frames else scene.frames // 2)
    m0 = {k: s.p.total_mass() for k, s in sims.items()}
    n0 = sims["off"].p.n
    wall = {k: 0.0 for k in sims}
    stats = {}
    for _ in range(frames):
        for k, s in sims.items():
            st = s.step(1.0 / scene.fps)
            wall[k] += st["wall_s"]
            stats[k] = st
    dt = 0.5 * min(s.dt_limit() for s in sims.values())
    rows = {k: [] for k in sims}
    totals = {k: [] for k in sims}
    for i in range(substeps):
        for k in (("off", "on") if i % 2 == 0 else ("on", "off")):
            t, r = _profiled_substeps(sims[k], dt, 1)
            totals[k] += t
            rows[k] += r
    rec = Reconstructor(sims["off"].dx, sims["off"].grid.size)
    meshes = {}
    for k, s in sims.items():
        d = s.particles_numpy()
        x = unit_points(d["x"], d["level"], s.d0, 3)
        meshes[k] = rec(x.astype(np.float32))[2]
    rng = np.random.default_rng(0)

    def mean_distance(a, b):  # vertices of a to b's surface, sampled ~20× finer than the field grid
        from scipy.spatial import cKDTree
        v = a.vertices[rng.choice(len(a.vertices), min(5000, len(a.vertices)), replace=False)]
        h = rec.surf.h / 20.0
        pts, _ = trimesh.sample.sample_surface(b, int(min(4e6, b.area / h ** 2)), seed=0)
        return float(np.mean(cKDTree(pts).query(v)[0]))
    dx = sims["off"].dx
    dist = 0.5 * (mean_distance(meshes["off"], meshes["on"]) + mean_distance(meshes["on"], meshes["off"])) / dx
    med = {k: float(np.median(v)) for k, v in totals.items()}
    stages = {k: {st: float(np.median([r[st] for r in rows[k]])) for st in rows[k][0] if any(r[st] for r in rows[k])}
              for k in sims}
    res = {"benchmark": "adaptive_sampling", "machine": _machine(arch), "scene": scene_name,
           "cells": list(sims["off"].cells), "time_s": sims["off"].t, "frames": frames,
           "particles_start": n0, "particles": {k: s.p.n for k, s in sims.items()},
           "per_level": stats["on"].get("n_per_level"), "mass_change": {k: s.p.total_mass() / m0[k] - 1 for k, s in sims.items()},
           "volume": {k: stats[k]["volume"] for k in sims}, "frames_wall_s": wall,
           "substep_median_s": med, "substep_all_s": totals, "stages_median_s": stages,
           "speedup": med["off"] / med["on"], "particle_ratio": sims["off"].p.n / max(1, sims["on"].p.n),
           "surface_mean_distance_dx": dist}
    print(f"\nadaptive sampling: {scene_name} scene, {sims['off'].cells} cells, t = {sims['off'].t:.3f} s "
          f"({frames} frames), backend {arch}")
    print(f"  particles: {res['particles']['off']} without, {res['particles']['on']} with "
          f"({res['particle_ratio']:.2f}x fewer); per level {res['per_level']}")
    print(f"  mass change: {res['mass_change']['off']:.2e} / {res['mass_change']['on']:.2e}; frames' wall "
          f"{wall['off']:.1f} / {wall['on']:.1f} s")
    print(f"  substep median: {1000 * med['off']:.1f} / {1000 * med['on']:.1f} ms = {res['speedup']:.2f}x faster "
          f"({substeps} substeps each, alternating)")
    print(f"    {'stage':12s} {'without':>8s} {'with':>8s}")
    for st in sorted(set(stages["off"]) | set(stages["on"]), key=lambda q: -stages["off"].get(q, 0.0)):
        print(f"    {st:12s} {1000 * stages['off'].get(st, 0.0):8.1f} {1000 * stages['on'].get(st, 0.0):8.1f} ms")
    print(f"  surfaces' mean distance: {dist:.3f} Δx")
    _save(out, f"adaptive_{scene_name}_{res_cells}_{arch}.json", res)
    return res


def stokes(out: Path, res_cells: int, arch: str, settle: float = 1.0, substeps: int = 6) -> dict:
    """The coupled Stokes solve's two methods on the honey scene's own states (`settle` s of pouring at
    `res` cells along the height, the scene's solver settings): per substep, from the same u*, CG on
    the stress–pressure dual (the reference) and MINRES on the velocity–pressure saddle point (the
    default, whose result the run keeps); wall time, iterations and the largest difference on the
    faces G2P reads (relative to max|u*|)."""
    from . import stokes as stk
    from .config import SolverParams, apply_overrides
    from .scenes import load_scene
    from .solver import Simulation
    scene = load_scene("honey", 3)
    prm = apply_overrides(SolverParams(), dict(scene.solver, **{"viscosity.coupling": "stokes",
                                                                "viscosity.stokes_solver": "minres"}))
    sim = Simulation(scene, prm, res=res_cells)
    n = max(1, int(round(settle * scene.fps)))
    for _ in range(n):
        sim.step(settle / n)
    rows = []
    stk.beside_the_dual(sim, rows)
    while len(rows) < substeps:
        sim.step(0.5 * sim.dt_limit())
    rows = rows[:substeps]
    med = {k: float(np.median([r[k] for r in rows])) for k in ("cg_s", "minres_s", "cg_iters", "minres_iters",
                                                                 "max_diff")}
    res = {"benchmark": "stokes_solvers", "machine": _machine(arch), "scene": "honey", "cells": list(sim.cells),
           "particles": sim.p.n, "t_s": sim.t, "substeps": rows, "median": med,
           "speedup": med["cg_s"] / med["minres_s"], "cg_max_iters": prm.viscosity.max_iters}
    print(f"\ncoupled Stokes solve on the honey scene, {sim.cells} cells, {sim.p.n} particles, t = {sim.t:.2f} s, "
          f"backend {arch}")
    print(f"  {'CG ms':>8} {'its':>5} {'conv':>5} {'MINRES ms':>10} {'its':>5} {'max|Δu|/max|u|':>15} {'faces>1%':>9}")
    for r in rows:
        print(f"  {1000 * r['cg_s']:8.0f} {r['cg_iters']:5d} {str(r['cg_converged']):>5} {1000 * r['minres_s']:10.0f} "
              f"{r['minres_iters']:5d} {r['max_diff']:15.2e} {r['faces_over_1pct']:5d}/{r['faces']}")
    print(f"  median: CG {1000 * med['cg_s']:.0f} ms, MINRES {1000 * med['minres_s']:.0f} ms: {res['speedup']:.1f}x faster")
    _save(out, f"stokes_honey_{res_cells}_{arch}.json", res)
    return res


def main(args) -> None:
    arch = backend.init(args.arch)
    out = Path(args.out)
    if args.what == "dam-break":
        dam_break(out, args.quick, arch, peers=args.peers, dim=args.dim)
    elif args.what == "render":
        render(out, arch, (24, 32) if args.quick else (24, 32, 48))
    elif args.what == "sheets":
        sheets(out, args.res, args.frames, arch, scene_name=args.scene or "sheet")
    elif args.what == "tension":
        tension(out, args.quick, arch)
    elif args.what == "viscosity":
        viscosity(out, args.res, args.quick, arch)
    elif args.what == "stokes":
        stokes(out, args.res, arch, substeps=6 if args.quick else 12)
    elif args.what == "adaptive":
        adaptive(out, args.res, arch, args.frames, scene_name=args.scene or "drop")
    elif args.what == "compare":
        from .abtest import compare
        compare(out, args.rev, args.res, args.substeps, scene_name=args.scene or "crown")
    else:
        breakdown(out, args.res, arch, scene_name=args.scene or "drop")


def viscosity(out: Path, res_cells: int, quick: bool, arch: str, substeps: int = 6) -> dict:
    """The viscous solve's cost against the pressure solve's on the same grid (a honey blob landed on
    the floor, 3D, `res` cells across; multigrid and Jacobi preconditioners), and speed against error of the viscosity cases (Nusselt film,
    rotating blob) at three resolutions, in the validation report's format (`validation.json` rows)."""

    from .config import SolverParams, ViscosityParams
    from .materials import HONEY, Liquid
    from .scene import LiquidBody, Scene
    from .shapes import Sphere
    from .solver import Simulation
    from .validation import nusselt_film, rotating_blob
    cost = []
    for mu, pc in ((HONEY.viscosity, "multigrid"), (150.0, "multigrid"), (HONEY.viscosity, "jacobi"), (150.0, "jacobi")):
        mat = Liquid("honey", HONEY.density, mu, HONEY.surface_tension, HONEY.color)
        L = 0.04
        scene = Scene("honey-blob", 3, (L, 0.75 * L, L), liquids=[LiquidBody(Sphere((0.5 * L, 0.3 * L, 0.5 * L),
                                                                                    0.25 * L))],
                      material=mat, frames=10, fps=10)
        sim = Simulation(scene, SolverParams(viscosity=ViscosityParams(enabled="true", preconditioner=pc)),
                         res=res_cells)
        sim.step(0.05)  # compile, fall and land
        dt = sim.dt_limit()
        vit, pit = [], []
        tot, rows = [], []
        for _ in range(substeps):  # one at a time: the solvers' iteration counts are read after each
            t1, r1 = _profiled_substeps(sim, dt, 1)
            tot += t1
            rows += r1
            vit.append(sim.viscosity.last["iters"])
            pit.append(sim.pressure.last["iters"])
        vis = [r["viscosity"] for r in rows]
        prs = [r["pressure"] for r in rows]
        cost.append(dict(mu_pa_s=mu, preconditioner=pc, cells=list(sim.cells), particles=sim.p.n, dt_s=dt,
                         dt_over_viscous_limit=dt / (mat.density * sim.dx ** 2 / mu),
                         substep_s=float(np.median(tot)), viscosity_s=float(np.median(vis)),
                         pressure_s=float(np.median(prs)), viscosity_iters=float(np.median(vit)),
                         pressure_iters=float(np.median(pit)),
                         ratio=float(np.median(np.array(vis) / np.array(prs)))))
    film_levels = (4, 8) if quick else (4, 8, 16)
    rot_levels = (16, 32) if quick else (16, 32, 64)
    film = [nusselt_film(n) for n in film_levels]
    rot = [rotating_blob(res=n) for n in rot_levels]
    cases = [
        {"case": "nusselt_film", "reference": "analytic: u(y) = (g sinθ/ν)(hy − y²/2), τ = 4h²/(π²ν)",
         "rows": [{"res": r["cells_across_h"], "error": r["profile_error"], "surface_error": r["surface_error"],
                   "tau_ratio": r["tau_ratio"], "wall_s": r["wall_s"], "cg_iters": r["cg_iters"]} for r in film]},
        {"case": "rotating_blob", "reference": "analytic: a rigid rotation keeps its angular momentum",
         "rows": [{"res": r["res"], "error": abs(r["drift_per_rev"]), "drift_per_rev": r["drift_per_rev"],
                   "wall_s": r["wall_s"], "cg_iters": r["cg_iters"]} for r in rot]},
    ]
    res = {"benchmark": "viscosity", "machine": _machine(arch), "cost": cost, "cases": cases}
    print(f"\nviscous solve vs pressure solve, 3D honey blob on the floor, backend {arch} (medians of {substeps})")
    print(f"{'μ Pa·s':>7} {'precond':>9} {'cells':>14} {'dt/limit':>8} {'visc ms':>8} {'iters':>6} {'press ms':>8} "
          f"{'iters':>6} {'ratio':>6}")
    for c in cost:
        print(f"{c['mu_pa_s']:>7g} {c['preconditioner']:>9} {str(tuple(c['cells'])):>14} {c['dt_over_viscous_limit']:>8.0f} "
              f"{1000 * c['viscosity_s']:>8.1f} {c['viscosity_iters']:>6.0f} {1000 * c['pressure_s']:>8.1f} "
              f"{c['pressure_iters']:>6.0f} {c['ratio']:>6.2f}")
    for case in cases:
        print(f"\n{case['case']} ({case['reference']})")
        for r in case["rows"]:
            print(f"  res {r['res']:>4}  error {r['error']:.3e}  wall {r['wall_s']:.2f} s  CG iterations {r['cg_iters']}")
    _save(out, f"viscosity_{res_cells}_{arch}.json", res)
    return res


def tension(out: Path, quick: bool, arch: str) -> dict:
    """Speed against error of the surface-tension cases (2D static drop: Laplace pressure and
    spurious currents; mode-2 oscillation: period; Taylor–Culick retraction of a free sheet; the
    capillary wave against Prosperetti, with the defaults and with the leapfrog and APIC) at three resolutions, the overdamped 3D drop (tension and
    the coupled viscous solve) and a 2D pair of drops of μ and μ/2 at two, in the validation report's row
    format (`tension_<arch>.json`)."""
    from .validation import capillary_wave, oscillating_drop, sheet_retraction, static_drop, viscous_drop, viscous_pair
    levels = (8, 16) if quick else (8, 16, 32)
    static = [static_drop(2, n) for n in levels]
    osc = [oscillating_drop(2, n) for n in levels]
    tc = [sheet_retraction(c, res=r) for c, r in ((2, 40), (4, 80), (8, 160))[: len(levels)]]
    wave = [capillary_wave(n) for n in levels]
    wave_apic = [capillary_wave(n, sets={"advection": "leapfrog", "transfer": "apic"}) for n in levels]
    vdrop = [viscous_drop(n, 10.0, duration=1.0, sets={"viscosity.coupling": "stokes"})
             for n in ((6,) if quick else (6, 8))]
    pair = [viscous_pair(n, sets={"viscosity.coupling": "stokes"}) for n in ((8,) if quick else (8, 16))]
    cases = [
        {"case": "static_drop_2d", "reference": "Laplace: Δp = σ/R; spurious currents relative to √(σ/(ρR))",
         "rows": [{"res": r["cells_per_diameter"], "error": abs(r["dp_error_max"]),
                   "spurious": r["spurious_particles"], "wall_s": r["wall_s"]} for r in static]},
        {"case": "oscillating_drop_2d", "reference": "Rayleigh: ω² = 6σ/(ρR³) (mode 2, inviscid)",
         "rows": [{"res": r["cells_per_diameter"], "error": abs(r["period_error"]),
                   "damping_per_s": r["damping_per_s"], "wall_s": r["wall_s"]} for r in osc]},
        {"case": "sheet_retraction_2d", "reference": "Taylor–Culick: V = √(2σ/(ρh)), a 2 mm sheet 2, 4, 8 cells thick",
         "rows": [{"res": r["cells_thick"], "error": abs(1.0 - r["ratio"]), "ratio": r["ratio"],
                   "wall_s": r["wall_s"]} for r in tc]},
        {"case": "capillary_wave_2d", "reference": "Prosperetti (1981), ν = 0.01 m²/s: RMS(a − a_ref)/a0 to ω0·t = 25, "
                                                   "cells per wavelength",
         "rows": [{"res": r["cells_per_wavelength"], "error": r["rms_over_a0"], "omega_ratio": r["omega_ratio"],
                   "decay_per_s": r["decay_per_s"], "decay_ref_per_s": r["decay_ref_per_s"], "wall_s": r["wall_s"]}
                  for r in wave]},
        {"case": "capillary_wave_2d_leapfrog_apic", "reference": "the same wave with advection=leapfrog, transfer=apic "
                                                                "(APIC keeps the wave's strain through the surface's PIC share)",
         "rows": [{"res": r["cells_per_wavelength"], "error": r["rms_over_a0"], "omega_ratio": r["omega_ratio"],
                   "decay_per_s": r["decay_per_s"], "decay_ref_per_s": r["decay_ref_per_s"], "wall_s": r["wall_s"]}
                  for r in wave_apic]},
        {"case": "viscous_drop_3d", "reference": "Stokes relaxation s = (20/19)σ/(μR) at Oh = 10, coupled solve "
                                                 "(viscosity.coupling=stokes), cells per diameter",
         "rows": [{"res": r["cells_per_diameter"], "error": abs(1.0 - r["rate_ratio"]), "rate_ratio": r["rate_ratio"],
                   "visc_iters": r["visc_iters"], "wall_s": r["wall_s"]} for r in vdrop]},
        {"case": "viscous_pair_2d", "reference": "two drops of μ and μ/2 (Oh 10, 5) relax at rates in the ratio 2 "
                                                 "(Stokes: s ∝ σ/(μR)), coupled solve, cells per diameter",
         "rows": [{"res": r["cells_per_diameter"], "error": abs(r["rate_ratio"] / r["rate_ratio_exact"] - 1.0),
                   "rate_ratio": r["rate_ratio"], "moved_m": max(r["moved_m"]), "wall_s": r["wall_s"]} for r in pair]},
    ]
    res = {"benchmark": "tension", "machine": _machine(arch), "cases": cases}
    for case in cases:
        print(f"\n{case['case']} ({case['reference']})")
        for r in case["rows"]:
            extra = ", ".join(f"{k} {v:.3g}" for k, v in r.items() if k not in ("res", "error", "wall_s"))
            print(f"  res {r['res']:>4}  error {r['error']:.3e}  wall {r['wall_s']:.2f} s  ({extra})")
    _save(out, f"tension_{arch}.json", res)
    return res
