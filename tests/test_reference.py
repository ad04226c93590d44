"""The reference data ship inside the package, each table with its source; nothing reads outside it."""
from pathlib import Path

import numpy as np
import pytest

from taichi_sheets import reference
from taichi_sheets.materials import PRESETS

ROOT = Path(__file__).resolve().parent.parent


def test_every_table_names_its_source_and_loads():
    names = reference.names()
    for want in ("dam_break_sph_reference.csv", "dam_break_martin_moyce_1952.csv", "materials.csv",
                 "prosperetti1981_onefluid_lambda1_sigma1_rho1_nu0.01_a0.01.csv"):
        assert want in names
    for n in names:
        assert len(reference.source(n)) > 40, n  # a real sentence of provenance, not an empty header
        cols = reference.load(n)
        lengths = {len(v) for v in cols.values()}
        assert len(lengths) == 1 and lengths.pop() >= 3, n


def test_tables_read_from_the_package_unless_overridden(tmp_path, monkeypatch):
    assert reference.folder() == Path(reference.__file__).resolve().parent
    (tmp_path / "x.csv").write_text("# made for this test, source: nobody\na,b\n1,2\n3,4\n5,6\n")
    monkeypatch.setenv("TAICHI_SHEETS_REFERENCE", str(tmp_path))
    assert reference.names() == ["x.csv"]
    assert np.array_equal(reference.load("x.csv")["b"], [2.0, 4.0, 6.0])
    with pytest.raises(FileNotFoundError, match="x.csv"):
        reference.load("nosuch.csv")
    monkeypatch.setenv("TAICHI_SHEETS_REFERENCE", str(tmp_path / "missing"))
    with pytest.raises(FileNotFoundError, match="TAICHI_SHEETS_REFERENCE"):
        reference.folder()


def test_material_presets_agree_with_their_source_table():
    t = reference.load("materials.csv")
    for i, name in enumerate(t["name"]):
        m = PRESETS[name]
        assert abs(m.density - t["density_kg_m3"][i]) <= 0.01 * t["density_kg_m3"][i], name
        assert abs(m.viscosity - t["viscosity_pa_s"][i]) <= 0.01 * t["viscosity_pa_s"][i], name
        assert abs(m.surface_tension - t["surface_tension_n_m"][i]) <= 0.01 * t["surface_tension_n_m"][i], name


def test_nothing_in_the_repository_points_outside_it():
    """A user's clone has no ../shared: docs, code and tests must not send anyone there."""
    bad = []
    for p in list(ROOT.glob("*.md")) + list(ROOT.glob("docs/**/*.md")) + list(ROOT.glob("taichi_sheets/**/*.py")) \
            + list(ROOT.glob("demos/*.py")) + list(ROOT.glob("benchmarks/*.md")):
        text = p.read_text(encoding="utf-8")
        for needle in ("../shared", "shared/SPEC", "shared/reference"):
            if needle in text:
                bad.append(f"{p.relative_to(ROOT)}: {needle}")
    assert not bad, bad
