"""Validation cases against references no one here wrote (`taichi_sheets/reference/`)."""
from __future__ import annotations

import math
import time

import numpy as np

from . import reference
from .config import SolverParams


def load_csv(name: str) -> dict[str, np.ndarray]:
    """A reference table shipped in the package (see `taichi_sheets.reference`)."""
    return reference.load(name)


def dam_break_front(cells_per_a: int, T_values=(1.0, 1.5, 2.0, 2.5, 3.0), dim: int = 2, length: float = 5.0,
                    params: SolverParams = SolverParams(), a: float = 0.146, seed: int = 0) -> dict:
    """Run the dam break (column a × 2a, slip walls, dry floor) and return the surge front
    Z = x_front/a at the dimensionless times T = t·√(2g/a). The tank is `length`·a long so the front
    stays clear of the far wall up to T = 3 (Z ≈ 4.1)."""
    from .scenes import load_scene
    from .solver import Simulation
    scene = load_scene("dam-break", dim, {"a": str(a), "length": str(length), "height": "2.2"})
    res = int(round(cells_per_a * length))
    sim = Simulation(scene, params, res=res, seed=seed)
    tscale = math.sqrt(2 * params.gravity / a)
    Z, wall, substeps = [], 0.0, 0
    for T in T_values:
        t0 = time.perf_counter()
        st = sim.step(T / tscale - sim.t)
        wall += time.perf_counter() - t0
        substeps += st["substeps"]
        x = sim.p.numpy()["x"]
        Z.append((float(x[:, 0].max()) + 0.5 * sim.d0) / a)
    return dict(T=list(T_values), Z=Z, wall_s=wall, sim_s=sim.t, substeps=substeps, particles=sim.p.n,
                cells=list(sim.cells), cells_per_a=cells_per_a, mass=sim.p.total_mass(), mass0=None)


def front_errors(result: dict) -> dict:
    """Relative front error against the SPH reference and deviation from Martin & Moyce (1952)."""
    ref = load_csv("dam_break_sph_reference.csv")
    exp = load_csv("dam_break_martin_moyce_1952.csv")
    T, Z = np.array(result["T"]), np.array(result["Z"])
    z_ref = np.interp(T, ref["T"], ref["Z"])
    sel = exp["a_inch"] == 2.25  # the larger column: the longer series
    z_exp = np.interp(T, exp["T"][sel], exp["Z"][sel])
    return dict(err_ref=((Z - z_ref) / z_ref).tolist(), dev_exp=((Z - z_exp) / z_exp).tolist(),
                z_ref=z_ref.tolist(), z_exp=z_exp.tolist())


def sheet_coverage(x: np.ndarray, radius: float, centre, r_in: float, r_out: float, axis: int = 1,
                   spacing: float | None = None, band: tuple | None = None) -> float:
    """Sheet integrity: the fraction of an annulus r_in ≤ r ≤ r_out (m) around `centre` in the plane
    normal to `axis` (a fine raster, spacing radius/2) that lies within `radius` of some particle
    projected onto that plane. 1 = an unbroken sheet, 0 = nothing there. In 2D the "annulus" is
    the two segments r_in ≤ |x − c| ≤ r_out along the other axis. With band = (lo, hi), only
    particles with lo ≤ x[axis] ≤ hi count (the sheet, not a puddle below it)."""
    from scipy.spatial import cKDTree
    x = np.asarray(x, float)
    if band is not None:
        x = x[(x[:, axis] >= band[0]) & (x[:, axis] <= band[1])]
    keep = [a for a in range(x.shape[1]) if a != axis]
    c = np.asarray(centre, float)[keep]
    h = spacing or 0.5 * radius
    if len(keep) == 1:
        t = np.arange(r_in, r_out, h)
        pts = np.concatenate([c[0] + t, c[0] - t])[:, None]
    else:
        ax = np.arange(-r_out, r_out + h, h)
        g = np.stack(np.meshgrid(ax, ax, indexing="ij"), -1).reshape(-1, 2)
        r = np.linalg.norm(g, axis=1)
        pts = c + g[(r >= r_in) & (r <= r_out)]
    if len(x) == 0 or len(pts) == 0:
        return 0.0
    tree = cKDTree(x[:, keep])
    d, _ = tree.query(pts, distance_upper_bound=radius)
    return float(np.mean(np.isfinite(d)))
