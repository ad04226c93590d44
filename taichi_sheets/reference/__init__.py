"""Published reference data the project validates against, shipped inside the package.

Each table is a CSV file beside this module: `#` lines first (the source, units and how the data
were made), then one header row naming the columns, then numbers (a trailing text column such as
a note is kept as strings). `TAICHI_SHEETS_REFERENCE` names another folder to read instead (a newer
or larger reference set); nothing here reads outside the package otherwise.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def folder() -> Path:
    """Where the tables are read from: $TAICHI_SHEETS_REFERENCE if set, else the package's own."""
    env = os.environ.get("TAICHI_SHEETS_REFERENCE")
    if env:
        p = Path(env)
        if not p.is_dir():
            raise FileNotFoundError(f"TAICHI_SHEETS_REFERENCE={env!r} is not a folder")
        return p
    return HERE


def names() -> list[str]:
    """The tables on offer (file names)."""
    return sorted(p.name for p in folder().glob("*.csv"))


def path(name: str) -> Path:
    p = folder() / name
    if not p.is_file():
        raise FileNotFoundError(f"reference table {name!r} not found in {folder()} (available: "
                                f"{', '.join(names()) or 'none'})")
    return p


def source(name: str) -> str:
    """The table's comment lines (its source), joined."""
    return "\n".join(l[1:].strip() for l in path(name).read_text().splitlines() if l.startswith("#"))


def load(name: str) -> dict[str, np.ndarray]:
    """Columns of a reference table by header name (floats where every value parses, else str)."""
    lines = [l for l in path(name).read_text().splitlines() if l.strip() and not l.startswith("#")]
    head = [h.strip() for h in lines[0].split(",")]
    rows = [[v.strip() for v in l.split(",", len(head) - 1)] for l in lines[1:]]
    out = {}
    for i, h in enumerate(head):
        col = [r[i] if i < len(r) else "" for r in rows]
        try:
            out[h] = np.array([float(v) for v in col])
        except ValueError:
            out[h] = np.array(col, dtype=object)
    return out
