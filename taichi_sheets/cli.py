"""The command line (SPEC §7). Exit 0 on success, 2 on bad input (one line naming the value and
its range), 1 on a simulation failure (with a hint)."""
from __future__ import annotations

import argparse
import sys

from .errors import ConfigError, SimulationError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, no usage dump
        print(f"taichi-sheets: error: {message} (see `taichi-sheets {self.prog.split()[-1]} --help`)",
              file=sys.stderr)
        raise SystemExit(2)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="taichi-sheets", description="FLIP liquid simulator that preserves thin sheets")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    ls = sub.add_parser("list", help="name the builtin scenes")
    ls.add_argument("--params", action="store_true", help="also list every --set key with its range")
    r = sub.add_parser("run", help="simulate a scene into an output folder")
    r.add_argument("scene", help="builtin scene name or path to a scene .py file")
    r.add_argument("--out", default="", help="output folder (default out/SCENE)")
    r.add_argument("--frames", type=int)
    r.add_argument("--fps", type=float)
    r.add_argument("--res", type=int, help="cells across the longest domain side")
    r.add_argument("--dim", type=int, choices=(2, 3))
    r.add_argument("--arch", default="cpu", help="cpu | gpu | cuda | vulkan")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a solver (cfl, pressure.tol, ...) or scene (scene.a, ...) parameter")
    r.add_argument("--no-render", action="store_true", help="write no preview images")
    r.add_argument("--no-mesh", action="store_true", help="write no surface meshes")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--resume", action="store_true", help="continue the run in --out from its last frame")
    r.add_argument("--quiet", action="store_true", help="no progress output")
    rd = sub.add_parser("render", help="render a particle cache to render/NNNN.png (fast preview splats)")
    rd.add_argument("dir")
    rd.add_argument("--turntable", type=int, default=0, metavar="N", help="N views around the last frame")
    rd.add_argument("--width", type=int, default=640)
    rd.add_argument("--height", type=int, default=0)
    b = sub.add_parser("bench", help="benchmarks (JSON under benchmarks/results/ plus a table)")
    b.add_argument("what", choices=("dam-break", "breakdown", "sheets"))
    b.add_argument("--quick", action="store_true", help="fewer, coarser resolutions")
    b.add_argument("--res", type=int, default=64, help="breakdown, sheets: cells across the longest side")
    b.add_argument("--scene", default=None, help="breakdown: drop (default) or crown; sheets: sheet (default) "
                   "or crown")
    b.add_argument("--frames", type=int, default=20, help="sheets: frames per configuration")
    b.add_argument("--arch", default="cpu")
    b.add_argument("--out", default="benchmarks/results")
    return p


def _list(params: bool) -> None:
    from .scenes import builtin_names, _module
    for name in builtin_names():
        print(f"{name:12s} {_module(name).SUMMARY}")
    if params:
        from dataclasses import fields
        from .config import SolverParams, Validated, range_text
        print("\n--set keys (solver):")
        prm = SolverParams()
        for f in fields(prm):
            sub = getattr(prm, f.name)
            for g in (fields(sub) if isinstance(sub, Validated) else [f]):
                key = f"{f.name}.{g.name}" if g is not f else f.name
                print(f"  {key:29s} {range_text(g.metadata):28s} {g.metadata.get('doc', '')}")
        print("scene.KEY: the scene's build() arguments (see its file under demos/)")


def _render(args) -> None:
    from pathlib import Path

    import imageio.v3 as iio
    import numpy as np

    from . import io as cache
    from .preview import render_particles
    d = Path(args.dir)
    meta = d / "scene.json"
    files = sorted((d / "particles").glob("*.ply"))
    if not meta.exists() or not files:
        raise ConfigError(f"render: {str(d)!r} holds no scene.json and particles/*.ply cache")
    m = cache.read_json(meta)
    size = np.array(m["grid"]["cells"]) * m["grid"]["dx_m"]
    color = (0.75, 0.88, 1.0)
    (d / "render").mkdir(exist_ok=True)
    h = args.height or None
    if args.turntable:
        rec = cache.read_ply(files[-1])
        x = np.stack([rec["x"], rec["y"], rec["z"]], 1)[:, : len(size)]
        (d / "turntable").mkdir(exist_ok=True)
        for k in range(args.turntable):
            img = render_particles(x, size, color, args.width, h, angle=2 * np.pi * k / args.turntable,
                                   spacing=m['grid']['d0_m'])
            iio.imwrite(d / "turntable" / cache.frame_name(k + 1, "png"), img)
        print(f"wrote {args.turntable} views to {d / 'turntable'}")
        return
    for f in files:
        rec = cache.read_ply(f)
        x = np.stack([rec["x"], rec["y"], rec["z"]], 1)[:, : len(size)]
        iio.imwrite(d / "render" / (f.stem + ".png"), render_particles(x, size, color, args.width, h, spacing=m['grid']['d0_m']))
    print(f"wrote {len(files)} images to {d / 'render'}")


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.cmd == "list":
            _list(args.params)
        elif args.cmd == "run":
            from .runner import RunSettings, run, split_sets
            out = run(RunSettings(scene=args.scene, out=args.out, frames=args.frames, fps=args.fps, res=args.res,
                                  dim=args.dim, arch=args.arch, sets=split_sets(args.set),
                                  render=not args.no_render, mesh=not args.no_mesh, seed=args.seed,
                                  resume=args.resume, progress=not args.quiet))
            print(f"wrote {out}")
        elif args.cmd == "render":
            _render(args)
        elif args.cmd == "bench":
            from . import bench
            bench.main(args)
        return 0
    except ConfigError as e:
        print(f"taichi-sheets: error: {e}", file=sys.stderr)
        return 2
    except SimulationError as e:
        print(f"taichi-sheets: simulation failed: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
