"""`taichi-sheets validate`: every validation case at three or more resolutions, its error against a
known answer beside its wall time, the observed order, in one report (report.md, validation.json,
plots of error against wall time).

A case is a declared entry (`Case`): what it measures, against what reference, at which
resolutions (`quick` for `--quick`), and a `measure(res) -> (error, details)`; adding one is a few
lines. The measures are the functions of `validation.py` that the tests also call, so a report and
the test suite read the same numbers. Wall times are of the measure alone, after one untimed run at
the coarsest resolution compiles its kernels (Taichi compiles on first use).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import ConfigError


@dataclass(frozen=True)
class Case:
    name: str
    what: str                 # the error, in words (with its normalisation)
    reference: str            # the known answer and its source
    unit: str                 # what a resolution counts
    full: tuple
    quick: tuple
    measure: Callable = field(repr=False)   # res -> (error ≥ 0, details dict)
    physics: str = "core"
    # an established solver on the same case, side by side (`peers.py`): its name, why it cannot run
    # here (None: it can), res -> (error, details), and its resolutions (full, quick) in its own unit
    peer: tuple | None = field(default=None, repr=False)   # (name, unavailable(), measure, unit, full, quick)


def _hydrostatic(res):
    from .scenes import load_scene
    from .solver import Simulation
    scene = load_scene("hydrostatic", 2)
    sim = Simulation(scene, res=res)
    for _ in range(20):
        st = sim.step(0.1)
    return st["max_speed"] / math.sqrt(9.81 * scene.params["depth"]), {"max_speed_m_s": st["max_speed"]}


def _free_fall(res):
    from .scene import LiquidBody, Scene
    from .shapes import Sphere
    from .solver import Simulation
    sim = Simulation(Scene("blob", 2, (1.0, 1.0), liquids=[LiquidBody(Sphere((0.5, 0.8), 0.08))]), res=res)
    y0 = sim.p.numpy()["x"][:, 1].mean()
    sim.step(0.3)                      # falls 0.44 m, clear of the floor
    drop = y0 - sim.p.numpy()["x"][:, 1].mean()
    expect = 0.5 * 9.81 * sim.t ** 2
    return abs(drop / expect - 1.0), {"drop_m": float(drop), "exact_m": expect}


def _standing_wave(res):
    from .validation import standing_wave
    r = standing_wave(res, periods=1.5)
    return abs(r["period_error"]), {"period_error": r["period_error"], "energy_ratio": r["energy_ratio"],
                                    "volume_change": r["volume_change"]}


def _poisson(n):
    from .validation import manufactured_poisson
    r = manufactured_poisson(n)
    return r["rel_error"], {"iters": r["iters"]}


def _dam_break(dim):
    def run(n):
        from .validation import dam_break_front, front_errors
        r = dam_break_front(n, T_values=(1.0, 2.0, 3.0), dim=dim)
        e = front_errors(r)
        return max(abs(v) for v in e["err_ref"]), {"Z": r["Z"], "err_ref": e["err_ref"], "dev_exp": e["dev_exp"],
                                                   "particles": r["particles"]}
    return run


def _dam_break_splishsplash(n, dim=2):
    from .peers import dam_break_splishsplash
    from .validation import front_errors
    r = dam_break_splishsplash(n, T_values=(1.0, 2.0, 3.0), dim=dim)
    e = front_errors(r)
    return max(abs(v) for v in e["err_ref"]), {"Z": r["Z"], "err_ref": e["err_ref"], "dev_exp": e["dev_exp"],
                                               "particles": r["particles"], "steps": r["steps"],
                                               "step_wall_s": r["wall_s"]}


def _peer_sph(dim=2):
    from .peers import SPLISHSPLASH, splishsplash_unavailable
    if dim == 3:  # the slab 0.5a deep: 40 per a is 64 k particles, ~1 min of DFSPH here
        return (SPLISHSPLASH, splishsplash_unavailable, lambda n: _dam_break_splishsplash(n, 3), "particles per a",
                (20, 30, 40), ())
    return (SPLISHSPLASH, splishsplash_unavailable, _dam_break_splishsplash, "particles per a", (20, 30, 40, 50),
            (20, 30, 50))


def _sheet(insert):
    def run(res):
        from .validation import free_sheet
        r = free_sheet(res, insert, steps=26)
        return 1.0 - r[25][1], {"coverage": r[25][1], "particles": r[25][2], "particles_start": r[0][2]}
    return run


# plain FLIP on the same case (no insertion), beside it as a peer: what the sheet method buys
_PLAIN_FLIP = ("plain FLIP (no insertion)", lambda: None, _sheet(False), "cells across", (24, 32, 48), (24, 32, 48))


def _film(upper):
    def run(n):
        from .validation import nusselt_film
        r = nusselt_film(n, upper_viscosity=upper)
        return r["profile_error"], {"surface_error": r["surface_error"], "cg_iters": r["cg_iters"]}
    return run


def _thin_film(n):
    from .validation import nusselt_film
    r = nusselt_film(n)
    return abs(r["flux_error"]), {"flux_error": r["flux_error"], "surface_error": r["surface_error"]}


def _retraction(n):
    from .validation import sheet_retraction
    r = sheet_retraction(n, res=80)
    return abs(r["ratio"] - 1.0), {"ratio": r["ratio"], "retracted_m": r["retracted_m"]}


def _rotation(res):
    from .validation import rotating_blob
    r = rotating_blob(res=res)
    return abs(r["drift_per_rev"]), {"drift_per_rev": r["drift_per_rev"], "cg_iters": r["cg_iters"]}


def _static_drop(n):
    from .validation import static_drop
    r = static_drop(2, n)
    return abs(r["dp_error"]), {"dp_error": r["dp_error"], "spurious_particles": r["spurious_particles"]}


def _oscillating_drop(n):
    from .validation import oscillating_drop
    r = oscillating_drop(2, n)
    return abs(r["period_error"]), {"period_error": r["period_error"], "damping_per_s": r["damping_per_s"]}


def _capillary_wave(n):
    from .validation import capillary_wave
    r = capillary_wave(n)
    return r["rms_over_a0"], {"omega_ratio": r["omega_ratio"], "decay_per_s": r["decay_per_s"],
                              "decay_ref_per_s": r["decay_ref_per_s"]}


def _viscous_drop(n):
    from .validation import viscous_drop
    r = viscous_drop(n, 10.0, sets={"viscosity.coupling": "stokes"})
    return abs(r["rate_ratio"] - 1.0), {"rate_ratio": r["rate_ratio"]}


CASES = [
    Case("hydrostatic", "largest speed after 2 s / √(gH)", "rest (exact: u = 0)", "cells across",
         (16, 32, 64), (16, 24, 32), _hydrostatic),
    Case("free_fall", "|drop / (½gt²) − 1| at t = 0.3 s", "½gt² (exact)", "cells across", (16, 32, 64), (16, 24, 32),
         _free_fall),
    Case("standing_wave", "|T / T_exact − 1|, a tank's gravest sloshing mode (3D, a/H = 0.13)",
         "linear water waves ω² = gk·tanh(kH)", "cells along the tank", (16, 24, 32, 48), (16, 24, 32),
         _standing_wave),
    Case("poisson", "max |p − p_exact| / max |p|", "manufactured p = (R² − r²)eˣ in a disc, p = 0 on its edge",
         "cells across", (16, 32, 64, 128), (16, 32, 64), _poisson),
    Case("dam_break_2d", "max over T = 1, 2, 3 of |Z − Z_ref| / Z_ref (surge front)",
         "PySPH EDAC (taichi_sheets/reference/dam_break_sph_reference.csv); Martin & Moyce 1952 beside it",
         "cells per a", (8, 16, 24, 32), (8, 12, 16), _dam_break(2), peer=_peer_sph()),
    Case("dam_break_3d", "as dam_break_2d, a 3D slab 0.5a deep", "the same PySPH front", "cells per a",
         (4, 6, 8), (), _dam_break(3), peer=_peer_sph(3)),
    Case("sheet_coverage", "1 − coverage of a free stretching sheet at t = 0.26 s (area ×6.4), with insertion",
         "an unbroken sheet (coverage 1); plain FLIP beside it", "cells across",
         (24, 32, 48), (24, 32, 48), _sheet(True), "sheets", peer=_PLAIN_FLIP),
    Case("nusselt_film", "max |u − u_exact| / u_surface", "Nusselt film u = (g sinθ/ν)(hy − y²/2)",
         "cells across h", (4, 8, 16), (4, 8, 16), _film(None), "viscosity"),
    Case("layered_film", "max |u − u_exact| / u_surface", "two-layer film (10 and 0.5 Pa·s), ∫ρg sinθ (h − s)/μ ds",
         "cells across h", (4, 8, 16), (4, 8, 16), _film(0.5), "viscosity"),
    Case("thin_film", "|q / q_exact − 1|, the film's flux down a 30° slope", "Nusselt film q = g sinθ h³/(3ν), "
         "down to half a cell thick (the wall-drag factor below a cell)", "cells across h", (0.5, 1, 2, 4),
         (0.5, 1, 2), _thin_film, "viscosity"),
    Case("rotating_blob", "|angular momentum lost per revolution|", "rigid rotation (no strain: exact conservation)",
         "cells across", (16, 32, 64), (16, 24, 32), _rotation, "viscosity"),
    Case("static_drop", "|Δp / (σ/R) − 1| (2D)", "Laplace's law", "cells per diameter", (8, 16, 32), (8, 12, 16),
         _static_drop, "surface tension"),
    Case("oscillating_drop", "|T / T_exact − 1|, mode 2 (2D)", "ω² = 6σ/(ρR³) (Rayleigh; 2D)", "cells per diameter",
         (8, 16, 32), (8, 12, 16), _oscillating_drop, "surface tension"),
    Case("sheet_retraction", "|V / V_TC − 1|, a free sheet's end (2D, water, 0.5 mm cells)",
         "Taylor–Culick V = √(2σ/(ρh))", "cells thick", (1, 2, 4), (1, 2, 4), _retraction, "surface tension"),
    Case("capillary_wave", "RMS(a − a_ref) / a0 over 25 τ", "Prosperetti 1981 (taichi_sheets/reference)",
         "cells per wavelength", (8, 16, 32), (8, 12, 16), _capillary_wave, "surface tension"),
    Case("viscous_drop", "|s / s_exact − 1|, Oh = 10 (3D, coupled solve)", "s = (20/19)σ/(μR) (Stokes limit)",
         "cells per diameter", (6, 8, 10), (), _viscous_drop, "surface tension + viscosity"),
]


ROUND_OFF = 1e-5  # errors below this are single precision's round-off: no order to read


def observed_order(rows) -> float:
    """−slope of log(error) against log(resolution) (least squares); nan with < 2 usable rows or where
    every error is at round-off (an exact case: rest, free fall)."""
    pts = [(r["res"], r["error"]) for r in rows if r["error"] > 0 and math.isfinite(r["error"])]
    if len(pts) < 2 or max(p[1] for p in pts) < ROUND_OFF:
        return float("nan")
    x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(-np.polyfit(x, y, 1)[0])


def _order(r) -> str:
    if math.isfinite(r["order"]):
        return f"{r['order']:.2f}"
    return "round-off" if all(x["error"] < ROUND_OFF for x in r["rows"]) else "n/a"


def run_case(case: Case, resolutions, progress=None, quick: bool = True) -> dict:
    case.measure(resolutions[0])  # compile its kernels (untimed)
    rows = []
    for res in resolutions:
        t0 = time.perf_counter()
        err, det = case.measure(res)
        rows.append(dict(res=res, error=float(err), wall_s=time.perf_counter() - t0, **det))
        if progress:
            progress(case, rows[-1])
    out = dict(case=case.name, what=case.what, reference=case.reference, unit=case.unit, physics=case.physics,
               rows=rows, order=observed_order(rows))
    if case.peer is not None:
        out["peers"] = [run_peer(case, quick, progress)]
    return out


def run_peer(case: Case, quick: bool, progress=None) -> dict:
    """The case's established solver at its own resolutions (timed the same way: its steps' wall
    time, in a subprocess), or the one line saying why it cannot run here."""
    name, unavailable, measure, unit, full, short = case.peer
    why = unavailable()
    if why:
        if progress:
            print(f"  {name}: skipped ({why})", flush=True)
        return dict(solver=name, unit=unit, skipped=why, rows=[])
    rows = []
    for res in (short if quick else full):
        t0 = time.perf_counter()
        err, det = measure(res)
        rows.append(dict(res=res, error=float(err), wall_s=det.get("step_wall_s", time.perf_counter() - t0), **det))
        if progress:
            progress(case, rows[-1], name)
    return dict(solver=name, unit=unit, rows=rows, order=observed_order(rows))


def select(names: str | None, quick: bool) -> list[Case]:
    cases = [c for c in CASES if (c.quick if quick else c.full)]
    if names:
        want = [n.strip() for n in names.split(",") if n.strip()]
        known = {c.name: c for c in CASES}
        bad = [n for n in want if n not in known]
        if bad:
            raise ConfigError(f"--cases: unknown case(s) {', '.join(bad)}; valid: {', '.join(known)}")
        cases = [known[n] for n in want]
        empty = [c.name for c in cases if not (c.quick if quick else c.full)]
        if empty:
            raise ConfigError(f"--cases {', '.join(empty)}: not part of --quick (too slow); run without --quick")
    return cases


def _plots(out: Path, results: list) -> list:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    files = []
    fig_all, ax_all = plt.subplots(figsize=(7, 5))
    ax_all.set_prop_cycle(color=plt.cm.tab20.colors)  # 12+ cases and peers: the default 10 colours repeat
    for r in results:
        rows = [x for x in r["rows"] if x["error"] > 0]
        if not rows:
            continue
        w, e = [x["wall_s"] for x in rows], [x["error"] for x in rows]
        fig, ax = plt.subplots(figsize=(5, 3.6))
        ax.loglog(w, e, "o-", label="taichi-sheets")
        for x in rows:
            ax.annotate(str(x["res"]), (x["wall_s"], x["error"]), textcoords="offset points", xytext=(4, 4), fontsize=8)
        for peer in r.get("peers", []):
            pr = [x for x in peer["rows"] if x["error"] > 0]
            if pr:
                ax.loglog([x["wall_s"] for x in pr], [x["error"] for x in pr], "s--", label=peer["solver"])
                for x in pr:
                    ax.annotate(str(x["res"]), (x["wall_s"], x["error"]), textcoords="offset points", xytext=(4, -10),
                                fontsize=8)
                ax.legend(fontsize=7)
                ax_all.loglog([x["wall_s"] for x in pr], [x["error"] for x in pr], "s--",
                              label=f"{r['case']}: {peer['solver']}")
        ax.set(xlabel="wall time (s)", ylabel="error", title=f"{r['case']} (order {_order(r)})")
        ax.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        f = out / f"{r['case']}.png"
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(f)
        ax_all.loglog(w, e, "o-", label=r["case"])
    ax_all.set(xlabel="wall time (s)", ylabel="error (each case's own measure)", title="error against wall time")
    ax_all.grid(True, which="both", alpha=0.3)
    ax_all.legend(fontsize=7, ncol=2)
    fig_all.tight_layout()
    f = out / "all.png"
    fig_all.savefig(f, dpi=110)
    plt.close(fig_all)
    return [f] + files


def _report(results: list, machine: dict, quick: bool, total_s: float) -> str:
    lines = [f"# taichi-sheets validation report{' (--quick)' if quick else ''}", "",
             f"Machine: {machine}. Total wall time {total_s:.0f} s. Errors against known answers; wall time of each "
             "run after its kernels compiled. Order: −slope of log error against log resolution.", "",
             "## Summary", "", "| case | physics | reference | finest | error there | order | wall s (all) |",
             "|---|---|---|---|---|---|---|"]
    for r in results:
        last = r["rows"][-1]
        lines.append(f"| {r['case']} | {r['physics']} | {r['reference']} | {last['res']} {r['unit']} | "
                     f"{last['error']:.3g} | {_order(r)} | {sum(x['wall_s'] for x in r['rows']):.1f} |")
    lines.append("")
    for r in results:
        lines += [f"## {r['case']}", "", f"Error: {r['what']}. Reference: {r['reference']}.", "",
                  f"![{r['case']}]({r['case']}.png)", ""]
        if all("particles" in x for x in r["rows"]):
            lines += [f"| {r['unit']} | particles | error | wall s |", "|---|---|---|---|"]
            lines += [f"| {x['res']} | {x['particles']} | {x['error']:.4g} | {x['wall_s']:.2f} |" for x in r["rows"]]
        else:
            lines += [f"| {r['unit']} | error | wall s |", "|---|---|---|"]
            lines += [f"| {x['res']} | {x['error']:.4g} | {x['wall_s']:.2f} |" for x in r["rows"]]
        lines += ["", f"Observed order {_order(r)}.", ""]
        for peer in r.get("peers", []):
            if peer.get("skipped"):
                lines += [f"Side by side: {peer['solver']} not run ({peer['skipped']}).", ""]
                continue
            lines += [f"Side by side, the same case with {peer['solver']}:", "",
                      f"| {peer['unit']} | particles | error | wall s |", "|---|---|---|---|"]
            lines += [f"| {x['res']} | {x.get('particles', '')} | {x['error']:.4g} | {x['wall_s']:.2f} |"
                      for x in peer["rows"]]
            lines += ["", f"Observed order {_order(peer)}.", ""]
    return "\n".join(lines) + "\n"


def main(args) -> None:
    from .bench import _machine
    cases = select(args.cases, args.quick)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} is a file; give a folder")
    out.mkdir(parents=True, exist_ok=True)
    machine = _machine(args.arch)
    t0 = time.perf_counter()
    results = []
    for case in cases:
        print(f"{case.name}: {case.what} at {', '.join(map(str, case.quick if args.quick else case.full))} "
              f"{case.unit}", flush=True)
        r = run_case(case, case.quick if args.quick else case.full,
                     lambda c, row, who=None: print(f"  {(who + ' ') if who else ''}{row['res']:>4} "
                                                    f"{c.peer[3] if who else c.unit}: error {row['error']:.4g}  "
                                                    f"({row['wall_s']:.1f} s)", flush=True), quick=bool(args.quick))
        results.append(r)
        print(f"  observed order {_order(r)}", flush=True)
        doc = {"machine": machine, "quick": bool(args.quick), "cases": results}
        (out / "validation.json").write_text(json.dumps(doc, indent=2, default=float) + "\n")  # kept as it goes
    total = time.perf_counter() - t0
    (out / "report.md").write_text(_report(results, machine, args.quick, total))
    plots = _plots(out, results)
    print(f"\n{'case':18s} {'finest':>8s} {'error':>10s} {'order':>9s} {'wall s':>8s}")
    for r in results:
        last = r["rows"][-1]
        print(f"{r['case']:18s} {last['res']:>8} {last['error']:>10.3g} {_order(r):>9s} "
              f"{sum(x['wall_s'] for x in r['rows']):>8.1f}")
    print(f"\nwrote {out / 'report.md'}, {out / 'validation.json'} and {len(plots)} plots ({total:.0f} s)")
