"""Tests of ocp.gait.library: the library record and its files, and the specification of a library.

Truths: a saved library loads back to the same numbers (CSV precision: 12 significant
digits) and its gaits still re-simulate to their g; the CSV declares the field held per row
in its first line, and files written before that line existed load the same. (The
specification files are tested with the command that reads them, tests/test_gaits_command.py.)
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from models.params import SwimmerParams
from ocp.gait import FIELD_ROW_COMMENT, Gait, GaitLibrary
from ocp.gait.sinusoid import SinusoidOrbit
from ocp.verdict import Verdict

CSV_HEADER = "t,x,y,theta,alpha1,alpha2,H_par,H_perp,Hx,Hy"
"""The columns of a scenario CSV (ocp.solution.Solution.to_csv_text) for a 3-link swimmer."""


def test_library_rejects_bad_records(straight_gait: Gait, gait_hmax_mT: float) -> None:
    with pytest.raises(ValueError, match="unique"):
        GaitLibrary(params=straight_gait.params, hmax_mT=gait_hmax_mT, gaits=(straight_gait, straight_gait))
    with pytest.raises(ValueError, match="another swimmer"):
        GaitLibrary(params=SwimmerParams.paper(alpha0=0.5), hmax_mT=gait_hmax_mT, gaits=(straight_gait,))


def test_load_of_a_folder_without_library_is_a_value_error(tmp_path) -> None:
    with pytest.raises(ValueError, match="library.json"):
        GaitLibrary.load(tmp_path)


def test_library_saves_and_loads_back(tmp_path, straight_gait: Gait, turning_gait: Gait, gait_orbit: SinusoidOrbit,
                                      gait_hmax_mT: float, gait_rotation_tol_um: float) -> None:
    lib = GaitLibrary(params=straight_gait.params, hmax_mT=gait_hmax_mT, gaits=(straight_gait, turning_gait),
                      baseline=gait_orbit.to_dict(), meta={"note": "test"})
    lib.save(tmp_path)
    meta = json.loads((tmp_path / "library.json").read_text())
    assert meta["params"] == straight_gait.params.to_dict()
    # the verdict record is saved beside the existing keys
    assert meta["gaits"][0]["verified"] and meta["gaits"][0]["verification"]["verified"]
    assert Verdict.from_dict(meta["gaits"][0]["judgement"]).verified
    back = GaitLibrary.load(tmp_path)
    assert [g.name for g in back.gaits] == ["straight", "turning"]
    assert back.baseline == json.loads(json.dumps(gait_orbit.to_dict()))
    for a, b in zip(lib.gaits, back.gaits):
        assert b.g == a.g and b.period_s == a.period_s and b.alpha_start_rad == a.alpha_start_rad
        assert b.energy_mT2_s == a.energy_mT2_s and b.verified == a.verified and b.verdict == a.verdict
        assert b.judgement is not None and b.judgement.state == a.judgement.state
        # CSV columns carry 12 significant digits
        np.testing.assert_allclose(b.t_s, a.t_s, rtol=1e-11, atol=0)
        np.testing.assert_allclose(b.H_start_mT, a.H_start_mT, rtol=1e-11, atol=1e-11 * gait_hmax_mT)
        np.testing.assert_allclose(b.Z, a.Z, rtol=1e-11, atol=1e-11)
        # the loaded field still does what the gait says
        _, Z = b.simulate_cycles(1)
        assert np.hypot(Z[-1, 0] - b.g[0], Z[-1, 1] - b.g[1]) <= gait_rotation_tol_um
    with open(tmp_path / "straight.csv") as fh:
        assert fh.readline().startswith(FIELD_ROW_COMMENT) and FIELD_ROW_COMMENT == "# field held per row: Hx,Hy (lab frame)"
        assert fh.readline().strip() == CSV_HEADER
    # pandas skips the comment line (comment="#"), numpy reads the rows after the two header lines
    frame = pd.read_csv(tmp_path / "straight.csv", comment="#")
    assert ",".join(frame.columns) == CSV_HEADER
    data = np.loadtxt(tmp_path / "straight.csv", delimiter=",", skiprows=2)
    np.testing.assert_array_equal(data, frame.to_numpy())
    np.testing.assert_allclose(data[:, -2:], back.gaits[0].H_start_mT, rtol=0, atol=0)


def test_library_files_without_the_comment_line_load_the_same(tmp_path, straight_gait: Gait, gait_hmax_mT: float) -> None:
    GaitLibrary(params=straight_gait.params, hmax_mT=gait_hmax_mT, gaits=(straight_gait,)).save(tmp_path)
    with_comment = GaitLibrary.load(tmp_path).gaits[0]
    csv = tmp_path / "straight.csv"
    csv.write_text("".join(csv.read_text().splitlines(keepends=True)[1:]))  # as written before the comment line
    assert csv.read_text().splitlines()[0] == CSV_HEADER
    without = GaitLibrary.load(tmp_path).gaits[0]
    np.testing.assert_array_equal(without.Z, with_comment.Z)
    np.testing.assert_array_equal(without.H_start_mT, with_comment.H_start_mT)
    # and a library.json of before the verdict record (no "judgement") loads, without one
    meta = json.loads((tmp_path / "library.json").read_text())
    del meta["gaits"][0]["judgement"]
    (tmp_path / "library.json").write_text(json.dumps(meta))
    old = GaitLibrary.load(tmp_path).gaits[0]
    assert old.judgement is None and old.verified == straight_gait.verified
