"""Sweep files (scenarios/sweep/spec.py): expansion into cells, their keys, ranges, and bad
files stopped before anything starts (exit 2, the key and value named on one line).

Truths: closed forms for the expanded ranges; the SHA-256 of the canonical JSON of a cell,
computed here, for the key (the committed results/sweeps/*/table.parquet rows must still be
found on a resume); the sweep file as written for the bad files.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from scenarios.__main__ import main
from scenarios.sweep.cells import CELL_CODE_VERSION
from scenarios.sweep.spec import SweepSpecError, cell_key, load_spec, package_version
from scenarios.specs import SpecError


# ---- the spec ------------------------------------------------------------------------------
def test_study_spec_expands_to_the_closed_form_grid():
    """The committed study: 34 angles (−170° … 170° by 10°, 0 excluded) × 4 scenarios."""
    spec = load_spec("alpha0")
    assert spec.bases == ("line", "circle", "complex", "rescue_line")
    (axis,) = spec.axes
    expected = [math.radians(10.0 * k) for k in range(-17, 18) if k != 0]
    assert len(axis.values) == 34
    np.testing.assert_allclose(axis.values, expected, rtol=0, atol=1e-15)
    assert len(spec.cells) == 136
    assert len({c.key for c in spec.cells}) == 136
    assert [c.key for c in load_spec("alpha0").cells] == [c.key for c in spec.cells]  # stable
    cell = spec.cells[0]
    assert cell.data["swimmer"]["rest_angles_rad"] == [0.0, expected[0]]
    kinds = tuple(k.name for k in spec.kinds)
    assert cell.key == cell_key(cell.base, cell.data, kinds, package_version())
    assert cell.key != cell_key(cell.base, cell.data, kinds, package_version() + ".post1")
    # cell code version 1 hashes as the keys did before it existed (the committed rows stay
    # valid): the SHA-256 of the canonical JSON without it, computed here; any other changes it
    import hashlib
    import json

    legacy = json.dumps({"base": cell.base, "data": cell.data, "kinds": list(kinds), "version": package_version()},
                        sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=True)
    assert CELL_CODE_VERSION == 1
    assert cell.key == hashlib.sha256(legacy.encode("utf-8")).hexdigest()[: len(cell.key)]
    assert cell.key != cell_key(cell.base, cell.data, kinds, package_version(), code_version=2)


def test_ranges_num_log_and_dotted_keys(sweep_file):
    """num/log ranges against their closed forms; TOML dotted keys equal quoted ones."""
    p = sweep_file(
        "r",
        'base = "line"\ncompute = ["kalman"]\n[axes]\nocp.hmax_mT = { start = 5, stop = 500, num = 3, spacing = "log" }\n'
        '"ocp.eps_um" = { start = 0.25, stop = 1.0, num = 4 }\n',
    )
    spec = load_spec(str(p))
    hmax, eps = spec.axes
    assert hmax.key == "ocp.hmax_mT" and eps.key == "ocp.eps_um"
    np.testing.assert_allclose(hmax.values, [5.0, 50.0, 500.0], rtol=1e-14)
    assert eps.values == (0.25, 0.5, 0.75, 1.0)
    assert len(spec.cells) == 12


# ---- bad specs -------------------------------------------------------------------------------
BAD_SPECS = [
    ('base = "line"\n[axes]\n"ocp.foo" = [1, 2]\n', ["ocp.foo"]),
    ('base = "line"\n[axes]\n"ocp.eps_um" = []\n', ["ocp.eps_um", "empty"]),
    ('base = "line"\n[axes]\n"swimmer.alpha0_rad" = [0.5, 4.0]\n', ["swimmer.alpha0_rad", "4.0"]),
    ('base = "line"\n[axes]\n"ocp.eps_um" = [0.5, -1.0]\n', ["ocp.eps_um", "-1.0"]),
    ('base = "line"\n[axes]\n"ocp.N" = [10, 2.5]\n', ["ocp.N", "2.5"]),
    ('base = "line"\ncompute = ["ocp", "gate"]\n', ["gate"]),
    ('base = "lin"\n', ["lin"]),
    ('base = "line"\n[axes]\n"swimmer.alpha0_rad" = { start = 0.1, stop = 1.0, step = 0.4 }\n', ["swimmer.alpha0_rad", "step"]),
    ('base = "line"\n[axes]\n"ocp.N" = { start = 10, stop = 30, step = 10, unit = "deg" }\n', ["ocp.N", "unit"]),
]


@pytest.mark.parametrize("text,named", BAD_SPECS, ids=[n[0] for _, n in BAD_SPECS])
def test_bad_spec_exits_2_naming_key_and_value_before_any_cluster(tmp_path, sweep_file, monkeypatch, capsys, text, named):
    _exits_2_naming_before_any_cluster(tmp_path, sweep_file, monkeypatch, capsys, text, named)


def _exits_2_naming_before_any_cluster(tmp_path, sweep_file, monkeypatch, capsys, text: str, named: list[str]) -> None:
    import distributed

    import scenarios.sweep.dask

    def no_cluster(*a, **k):
        raise AssertionError("a cluster was started for a bad spec")

    monkeypatch.setattr(scenarios.sweep.dask, "start_local_cluster", no_cluster)
    monkeypatch.setattr(distributed, "Client", no_cluster)
    p = sweep_file("bad", text)
    out = tmp_path / "out"
    assert main(["sweep", str(p), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for word in named:
        assert word in err, err
    assert not (out / "sweeps").exists()  # nothing written either


BAD_GAIT_SPECS = [
    ('base = "line"\ncompute = ["gait"]\n[axes]\n"gait.hmax_mT" = [50.0, -5.0]\n', ["gait.hmax_mT", "-5.0"]),
    ('base = "line"\ncompute = ["gait"]\n[set]\n"gait.hmax_mT" = 50.0\n"gait.hmx" = 1\n', ["gait.hmx"]),
    ('base = "line"\ncompute = ["gait"]\n[set]\n"gait.hmax_mT" = 50.0\n[axes]\n"gait.N" = [24, 0]\n', ["gait.N", "0"]),
    ('base = "line"\ncompute = ["gait"]\n[set]\n"gait.N" = 24\n', ["gait.hmax_mT", "required"]),
    ('base = "line"\ncompute = ["gait"]\n[set]\n"gait.hmax_mT" = 50.0\n"gait.speed_um_per_s" = 1.0\n', ["gait.speed_um_per_s", "column"]),
    ('base = "line"\ncompute = ["gait"]\n[set]\n"gait.hmax_mT" = 50.0\n"gait.spec" = "tabel"\n', ["gait.spec", "tabel"]),
    ('base = "line"\ncompute = ["gait"]\n[set]\n"gait.hmax_mT" = 50.0\n[figure]\nx = "gait.N"\nlines = "a"\n', ["[figure]", "'gait.N' is not an axis"]),
]


@pytest.mark.parametrize("text,named", BAD_GAIT_SPECS, ids=[n[0] for _, n in BAD_GAIT_SPECS])
def test_bad_gait_spec_exits_2_naming_key(tmp_path, sweep_file, monkeypatch, capsys, text, named):
    _exits_2_naming_before_any_cluster(tmp_path, sweep_file, monkeypatch, capsys, text, named)


def test_sweep_spec_error_is_a_spec_error_with_close_names(sweep_file):
    """The loader's error class is the house's (a ValueError), and an unknown key gets the
    closest allowed ones."""
    with pytest.raises(SweepSpecError) as err:
        load_spec(str(sweep_file("typo", 'base = "line"\ncomptue = ["ocp"]\n')))
    assert isinstance(err.value, SpecError) and isinstance(err.value, ValueError)
    assert "comptue" in str(err.value) and "did you mean compute" in str(err.value)
