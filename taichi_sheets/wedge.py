"""Wedges: one scene run at every combination of a few parameter values (`taichi-sheets wedge SCENE
--set KEY=V1,V2 --res R1,R2`), each variant its own run folder under --out, then a summary
(`wedge.json`, `summary.md`: each variant's settings and run statistics) and a contact sheet of
the last frames (`contact.png`).

The variants are Ray tasks when Ray is installed (the `ray` extra): a local Ray runtime by default
(one task per core), a cluster with `--address` (its workers need taichi-sheets installed and --out
on a file system they share). Without Ray they run one after another in this process. A variant whose
folder holds all its frames is skipped and a partly finished one resumes, so a killed wedge goes on
where it stopped when started again."""
from __future__ import annotations

import itertools
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import io as cache
from .errors import ConfigError, SimulationError

MAX_VARIANTS = 256


@dataclass
class Variant:
    name: str
    res: int | None
    sets: dict = field(default_factory=dict)


def _values(text: str, what: str) -> list[str]:
    vals = [v.strip() for v in text.split(",")]
    if not vals or any(v == "" for v in vals):
        raise ConfigError(f"{what} {text!r}: give comma-separated values, e.g. cfl=1,2,4")
    return vals


def variants(set_items: list[str], res: str | None) -> list[Variant]:
    """Every combination of the --set KEY=V1,V2 lists and the --res list, each with a folder name."""
    axes: list[tuple[str, list[str]]] = []
    for it in set_items or []:
        if "=" not in it:
            raise ConfigError(f"--set {it!r} is not KEY=V1,V2,...")
        k, v = it.split("=", 1)
        if any(k.strip() == a for a, _ in axes):
            raise ConfigError(f"--set {k.strip()!r} is given twice: list its values once, KEY=V1,V2")
        axes.append((k.strip(), _values(v, f"--set {k.strip()}")))
    res_list: list[int | None] = [None]
    if res:
        try:
            res_list = [int(r) for r in _values(res, "--res")]
        except ValueError:
            raise ConfigError(f"--res {res!r} is not valid: comma-separated whole numbers of cells, e.g. 32,48") from None
    n = len(res_list) * int(np.prod([len(v) for _, v in axes])) if axes else len(res_list)
    if n > MAX_VARIANTS:
        raise ConfigError(f"the wedge has {n} variants: valid range [1, {MAX_VARIANTS}] (fewer values per --set)")
    out = []
    for r in res_list:
        for combo in itertools.product(*[v for _, v in axes]):
            sets = {k: v for (k, _), v in zip(axes, combo)}
            parts = ([f"res{r}"] if r is not None else []) + [f"{k}={v}" for k, v in sets.items()]
            name = re.sub(r"[^A-Za-z0-9._=+-]", "_", "__".join(parts)) or "default"
            out.append(Variant(name, r, sets))
    return out


def _finished(folder: Path, frames: int | None) -> bool:
    meta_path = folder / "scene.json"
    if not meta_path.exists():
        return False
    want = int(frames or cache.read_json(meta_path)["run"]["frames"])
    return (folder / "particles" / cache.frame_name(want, "ply")).exists()


def run_variant(base, v: Variant, folder: str) -> dict:
    """Run (or resume) one variant; returns its summary row. Used in-process and as a Ray task."""
    from .runner import run
    folder = Path(folder)
    s = replace(base, out=str(folder), res=v.res if v.res is not None else base.res,
                sets={**base.sets, **v.sets}, resume=(folder / "scene.json").exists(), overwrite=False)
    run(s)
    return summary_row(v, folder)


def summary_row(v: Variant, folder: Path) -> dict:
    meta = cache.read_json(folder / "scene.json")
    rows = cache.read_stats(folder / "stats.jsonl")
    last = rows[-1] if rows else {}
    return {"variant": v.name, "folder": str(folder), "res": meta["run"]["res"], "sets": v.sets,
            "frames": len(rows), "wall_s": float(sum(r.get("wall_s", 0.0) for r in rows)),
            "substeps": int(sum(r.get("substeps", 0) for r in rows)),
            "n_particles": last.get("n_particles"), "max_speed": last.get("max_speed"),
            "mass_kg": last.get("mass"), "volume_m3": last.get("volume"), "max_cfl": last.get("max_cfl")}


def ray_runtime(address: str | None, workers: int | None):
    """The Ray module, initialised (a local runtime of `workers` CPUs, or the cluster at `address`); None
    when Ray is not installed (an `address` then is an error)."""
    try:
        import ray
    except ImportError:
        if address:
            raise ConfigError('--address needs Ray: pip install "taichi-sheets[ray]"') from None
        return None
    if not ray.is_initialized():
        kw = dict(address=address) if address else dict(num_cpus=workers) if workers else {}
        ray.init(include_dashboard=False, log_to_driver=False, logging_level="ERROR", **kw)
    return ray


def wedge(base, set_items: list[str], res: str | None, out, address: str | None = None,
          workers: int | None = None, use_ray: bool = True, say=print) -> Path:
    """Run every variant of the wedge into out/<variant>/, then write the summary and contact sheet."""
    vs = variants(set_items, res)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    if workers is not None and not (1 <= workers <= 1024):
        raise ConfigError(f"--workers {workers} is out of range: valid range [1, 1024]")
    todo = [v for v in vs if not _finished(out / v.name, base.frames)]
    for v in vs:
        if v not in todo:
            say(f"wedge: {v.name} is finished, skipped")
    quiet = replace(base, progress=False)
    rows = {}
    ray = ray_runtime(address, workers) if (use_ray and todo) else None
    if ray is not None:
        task = ray.remote(num_cpus=1)(run_variant)
        pending = {task.remote(quiet, v, str((out / v.name).resolve())): v for v in todo}
        say(f"wedge: {len(todo)} variants as Ray tasks ({'cluster ' + address if address else 'local runtime'})")
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            v = pending.pop(done[0])
            try:
                rows[v.name] = ray.get(done[0])
            except ray.exceptions.RayTaskError as e:
                _named(v, getattr(e, "cause", None) or e)
            say(f"wedge: {v.name} done ({len(rows)}/{len(todo)})")
    else:
        if todo and use_ray:
            say(f"wedge: Ray is not installed (the `ray` extra): running the {len(todo)} variants one after another")
        for k, v in enumerate(todo):
            say(f"wedge: {v.name} ({k + 1}/{len(todo)})")
            try:
                rows[v.name] = run_variant(quiet, v, str(out / v.name))
            except (ConfigError, SimulationError) as e:
                _named(v, e)
    table = [rows.get(v.name) or summary_row(v, out / v.name) for v in vs]
    cache.write_json(out / "wedge.json", {"scene": base.scene, "variants": table})
    (out / "summary.md").write_text(_markdown(base.scene, table))
    sheet = contact_sheet(out, vs)
    say(f"wedge: {len(vs)} variants; summary {out / 'summary.md'}" + (f", contact sheet {sheet}" if sheet else ""))
    return out


def _named(v: Variant, cause: BaseException):
    """Raise a variant's failure as the CLI reports it (exit 2 for bad input, 1 otherwise), naming the variant;
    the finished variants stay on disk and the next start skips them."""
    if isinstance(cause, ConfigError):
        raise ConfigError(f"variant {v.name}: {cause}") from None
    raise SimulationError(f"variant {v.name}: {cause}") from None


def _fmt(x, spec):
    return "–" if x is None else format(x, spec)


def _markdown(scene: str, table: list[dict]) -> str:
    lines = [f"# Wedge of `{scene}`", "", "Each variant's run; the last four columns at its last frame.", "",
             "| variant | res | frames | substeps | wall s | particles | max speed m/s | mass kg | volume m³ |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in table:
        lines.append(f"| {r['variant']} | {r['res']} | {r['frames']} | {r['substeps']} | {r['wall_s']:.1f} | "
                     f"{_fmt(r['n_particles'], 'd')} | {_fmt(r['max_speed'], '.3g')} | {_fmt(r['mass_kg'], '.6g')} | "
                     f"{_fmt(r['volume_m3'], '.6g')} |")
    return "\n".join(lines) + "\n"


def contact_sheet(out: Path, vs: list[Variant]) -> Path | None:
    """contact.png: each variant's last rendered frame with its name; None when none has images."""
    import imageio.v3 as iio
    shots = []
    for v in vs:
        pngs = sorted((out / v.name / "render").glob("*.png"))
        if pngs:
            shots.append((v.name, iio.imread(pngs[-1])[..., :3]))
    if not shots:
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cols = min(4, len(shots))
    rows = (len(shots) + cols - 1) // cols
    h, w = shots[0][1].shape[:2]
    fig, axs = plt.subplots(rows, cols, figsize=(cols * 3.2, rows * 3.2 * h / w + 0.4 * rows), squeeze=False)
    for ax in axs.ravel():
        ax.axis("off")
    for ax, (name, im) in zip(axs.ravel(), shots):
        ax.imshow(im)
        ax.set_title(name.replace("__", "  "), fontsize=8)
    fig.tight_layout()
    path = out / "contact.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
