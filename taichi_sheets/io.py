"""Caches on disk (SPEC §7): particle PLY files, per-frame stats, scene.json and checkpoints.

Every file is written to a temporary name and renamed, so a run killed at any moment leaves only
whole files behind.
"""
from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import numpy as np

from .errors import ConfigError

PLY_FIELDS = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("vx", "<f4"), ("vy", "<f4"), ("vz", "<f4"),
              ("radius", "<f4"), ("mass", "<f4"), ("flags", "<i4")]
_PLY_TYPES = {"<f4": "float", "<i4": "int"}


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def frame_name(frame: int, ext: str) -> str:
    return f"{frame:04d}.{ext}"


def write_ply(path, x, v, radius, mass, flags) -> None:
    """Binary little-endian PLY point cloud: x y z vx vy vz radius mass flags (SI units; 2D z = 0)."""
    n = len(x)
    rec = np.zeros(n, dtype=PLY_FIELDS)
    d = x.shape[1]
    for i, c in enumerate("xyz"[:d]):
        rec[c] = x[:, i]
        rec["v" + c] = v[:, i]
    rec["radius"], rec["mass"], rec["flags"] = radius, mass, flags
    header = ["ply", "format binary_little_endian 1.0", "comment taichi-sheets particles (SI units)",
              f"element vertex {n}"]
    header += [f"property {_PLY_TYPES[t]} {name}" for name, t in PLY_FIELDS]
    header.append("end_header")
    _atomic_write(Path(path), ("\n".join(header) + "\n").encode("ascii") + rec.tobytes())


def read_ply(path) -> np.ndarray:
    """Read a PLY written by `write_ply` into a structured array; a damaged file is a ConfigError
    that names it (a truncated copy, another program's PLY)."""
    raw = Path(path).read_bytes()
    try:
        end = raw.index(b"end_header\n") + len(b"end_header\n")
        head = raw[:end].decode("ascii").splitlines()
        n = int(next(h for h in head if h.startswith("element vertex")).split()[-1])
        props = [h.split()[-1] for h in head if h.startswith("property")]
    except (ValueError, StopIteration, UnicodeDecodeError):
        raise ConfigError(f"{str(path)!r} is not a particle PLY (no readable header)") from None
    if props != [name for name, _ in PLY_FIELDS]:
        raise ConfigError(f"{str(path)!r}: properties {props} are not taichi-sheets' {[f for f, _ in PLY_FIELDS]}")
    have = (len(raw) - end) // np.dtype(PLY_FIELDS).itemsize
    if have < n:
        raise ConfigError(f"{str(path)!r} is truncated: its header declares {n} particles, the file holds {have}")
    return np.frombuffer(raw[end:], dtype=PLY_FIELDS, count=n)


def write_json(path, obj) -> None:
    _atomic_write(Path(path), (json.dumps(obj, indent=2, default=_jsonable) + "\n").encode())


def read_json(path) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{str(path)!r} is not valid JSON ({e})") from None


def _jsonable(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, tuple):
        return list(o)
    return str(o)


def write_stats(path, rows: list[dict]) -> None:
    """Rewrite stats.jsonl with `rows` (kept in memory; small), atomically."""
    text = "".join(json.dumps(r, default=_jsonable) + "\n" for r in rows)
    _atomic_write(Path(path), text.encode())


def read_stats(path) -> list[dict]:
    p = Path(path)
    if not p.exists():
        return []
    rows = []
    for k, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as e:
            raise ConfigError(f"{str(p)!r} line {k} is not a stats row ({e.msg}); delete the file's bad "
                              "lines or start a new run") from None
        if not isinstance(row, dict) or "frame" not in row:
            raise ConfigError(f"{str(p)!r} line {k} is not a stats row (no 'frame')")
        rows.append(row)
    return rows


def save_checkpoint(path, state: dict) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **state)
    os.replace(tmp, path)


def load_checkpoint(path) -> dict:
    try:
        with np.load(path) as d:
            return {k: d[k] for k in d.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise ConfigError(f"checkpoint {str(path)!r} is unreadable ({type(e).__name__}: {e}); it is truncated "
                          "or damaged: delete it to restart the run from frame 0") from None
