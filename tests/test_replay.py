"""Replaying saved trajectories (ocp.replay, ``python -m scenarios replay``).

Truths used: a trajectory the product saved was produced by its own field (a collocation
plan's re-simulation, the explicit method's closed loop, the long move's and the gait's
CVODES runs), so re-simulating that field from the file's first row must give the file's
rows back to the verdict's tolerance (1e-3 body lengths), whichever frame the file says its
field is held in; a file whose field was changed must not (exit 3). The files replayed are
the ones a run writes in the test (ocp, explicit, resim) and committed results of the
repository for the kinds a test cannot afford to recompute (a long move, whose first 1 500
rows are replayed, and a gait cycle).
"""

from __future__ import annotations

from pathlib import Path as FsPath

import pytest

from ocp.replay import replay_csv
from scenarios import runner
from scenarios.__main__ import EXIT_OK, EXIT_UNVERIFIED, main
from scenarios.registry import load_file

REPO = FsPath(__file__).resolve().parent.parent
LONG_MOVE_ROWS: int = 1500
"""Rows of the committed long move replayed (about 40 cycles: seconds, not minutes)."""
TAMPER_ROW: int = 3
"""The row whose field a tampered copy changes."""


@pytest.fixture(scope="module")
def solved(tmp_path_factory: pytest.TempPathFactory, short_circle_toml: str) -> FsPath:
    out = tmp_path_factory.mktemp("replay")
    toml = out / "case.toml"
    toml.write_text(short_circle_toml, encoding="utf-8")
    res = runner.solve_scenario(load_file(toml), out, progress=False, gif=False, log=lambda *a: None)
    assert res.status == "verified"
    return res.out_dir


@pytest.mark.parametrize("stem", ["ocp", "explicit", "ocp_resim"])
def test_the_files_a_run_writes_replay_within_tolerance(solved: FsPath, stem: str) -> None:
    rep = replay_csv(solved / f"{stem}.csv")
    assert rep.within, rep.line()
    assert rep.convention.startswith("linear body" if stem == "explicit" else "held body")
    assert "from its first line" in rep.convention  # the file says it itself


def test_a_committed_long_move_and_gait_replay_in_the_lab_frame(tmp_path: FsPath) -> None:
    src = REPO / "results" / "long_line" / "longrange.csv"
    lines = src.read_text().splitlines()
    head = 2 if lines[0].startswith("#") else 1  # files saved before the convention line
    part = tmp_path / "longrange.csv"
    part.write_text("\n".join(lines[: head + LONG_MOVE_ROWS]) + "\n")
    (tmp_path / "longrange.json").write_text((src.with_suffix(".json")).read_text())  # method, frame, swimmer
    rep = replay_csv(part)
    assert rep.within and rep.rows == LONG_MOVE_ROWS, rep.line()
    gait = replay_csv(REPO / "results" / "gaits" / "table_50mT" / "fastest.csv")
    assert gait.within and "lab" in gait.convention, gait.line()


def test_a_tampered_file_is_refused_with_exit_3(solved: FsPath, tmp_path: FsPath, capsys: pytest.CaptureFixture[str]) -> None:
    lines = (solved / "ocp.csv").read_text().splitlines()
    cols = lines[1].split(",")
    row = lines[2 + TAMPER_ROW].split(",")
    j = cols.index("H_par")
    row[j] = f"{float(row[j]) + 50.0:.12g}"  # 50 mT more on one interval
    lines[2 + TAMPER_ROW] = ",".join(row)
    bad = tmp_path / "ocp.csv"
    bad.write_text("\n".join(lines) + "\n")
    (tmp_path / "ocp.json").write_text((solved / "ocp.json").read_text())
    assert main(["replay", str(bad)]) == EXIT_UNVERIFIED
    assert "beyond the tolerance" in capsys.readouterr().out
    assert main(["replay", str(solved / "ocp.csv")]) == EXIT_OK
