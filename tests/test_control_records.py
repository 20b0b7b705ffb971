"""The execution study's row files and what a run reuses of the previous one (ocp.control.records).

Truths used: the rows as the draws computed them (files hold 9 significant digits, hence
rel 1e-8); the file convention (a first comment line naming the field columns held per row);
the reuse rules of the module (same settings and plan, or nothing is tabled together).
"""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from ocp.control.records import (
    DRAWS_COMMENT,
    FAN_COMMENT,
    draws_csv_text,
    fan_csv_text,
    previous_run,
    read_rows,
)
from ocp.control.study import DrawJob, StudySettings, draw_rows
from ocp.files import to_json
from ocp.solution import Solution
from scenarios.execute import study_case


def _write_run(folder, rows, settings, status=None):
    (folder / "draws.csv").write_text(draws_csv_text(rows), encoding="utf-8")
    (folder / "fan_tvlqr.csv").write_text(fan_csv_text(rows), encoding="utf-8")
    summary = {"settings": settings.to_dict(), "methods": {"tvlqr": {}}}
    if status:
        summary["status"] = status
    (folder / "summary.json").write_text(to_json(summary), encoding="utf-8")


def test_keep_reads_back_the_previous_run_and_refuses_another(tmp_path, control_plan):
    """--keep: the rows and fans of a previous run are read back as written (draws.csv holds
    9 significant digits, hence rel 1e-8), and a run with other settings or another plan is
    refused rather than tabled with it."""
    plan = control_plan
    plan.save(tmp_path / "plan")
    st = StudySettings(draws=2, methods=("tvlqr",))
    rows = draw_rows(DrawJob(study_case, "circle", "tvlqr", st, str(tmp_path / "plan")), [3, 4])
    _write_run(tmp_path, rows, st)
    same = Solution.load(tmp_path / "plan")
    prev = previous_run(tmp_path, StudySettings(draws=1, methods=("mpc",), workers=1), same, keep=True)
    assert prev.kept == ["tvlqr"] and prev.summary["settings"] == json.loads(to_json(st.to_dict()))
    assert previous_run(tmp_path, StudySettings(methods=("tvlqr",)), same, keep=True).kept == []  # re-run, nothing kept
    back = read_rows(tmp_path, ["tvlqr"])["tvlqr"]
    assert [r["seed"] for r in prev.rows["tvlqr"]] == [r["seed"] for r in back]
    for a, b in zip(rows, back):
        for key in ("seed", "status", "success", "replans"):
            assert a[key] == b[key]
        for key in ("max_error_um", "final_error_um", "energy_mT2_s", "energy_overhead"):
            assert b[key] == pytest.approx(a[key], rel=1e-8)
        assert b["_fan"] == pytest.approx(a["_fan"], rel=1e-8, abs=1e-12)
    with pytest.raises(ValueError, match="other settings"):
        previous_run(tmp_path, StudySettings(methods=("mpc",), per_interval=2), same, keep=True)
    other = replace(same, H=same.H * (1.0 + 1e-6))
    with pytest.raises(ValueError, match="plan"):
        previous_run(tmp_path, StudySettings(methods=("mpc",)), other, keep=True)


def test_files_declare_their_field_columns_and_read_without_the_declaration(tmp_path, control_plan):
    """Every row file opens with its file-convention line; files written before it (no
    comment line) read back the same rows."""
    plan = control_plan
    plan.save(tmp_path / "plan")
    st = StudySettings(draws=1, methods=("open_loop",))
    rows = draw_rows(DrawJob(study_case, "circle", "open_loop", st, str(tmp_path / "plan")), [0])
    text, fan = draws_csv_text(rows), fan_csv_text(rows)
    assert text.splitlines()[0] == DRAWS_COMMENT and fan.splitlines()[0] == FAN_COMMENT
    assert DRAWS_COMMENT.startswith("# field held per row: ") and FAN_COMMENT.startswith("# field held per row: ")
    old = tmp_path / "old"
    old.mkdir()
    (old / "draws.csv").write_text(text.split("\n", 1)[1], encoding="utf-8")
    (old / "fan_open_loop.csv").write_text(fan.split("\n", 1)[1], encoding="utf-8")
    new = tmp_path / "new"
    new.mkdir()
    (new / "draws.csv").write_text(text, encoding="utf-8")
    (new / "fan_open_loop.csv").write_text(fan, encoding="utf-8")
    a, b = read_rows(old, ["open_loop"])["open_loop"], read_rows(new, ["open_loop"])["open_loop"]
    assert [r["max_error_um"] for r in a] == [r["max_error_um"] for r in b]
    assert (a[0]["_fan"] == b[0]["_fan"]).all()


def test_an_interrupted_run_is_resumed_only_with_the_same_settings_and_plan(tmp_path, control_plan):
    """After an interrupted run (summary status "interrupted") the rows it finished are
    reused for the seeds this run asks for; after a completed one nothing is (a re-run
    recomputes); other settings: not resumed, said through the log."""
    plan = control_plan
    plan.save(tmp_path / "plan")
    st = StudySettings(draws=2, methods=("tvlqr",))
    rows = draw_rows(DrawJob(study_case, "circle", "tvlqr", st, str(tmp_path / "plan")), [0, 1])
    _write_run(tmp_path, rows, st, status="interrupted")
    same = Solution.load(tmp_path / "plan")
    prev = previous_run(tmp_path, replace(st, draws=3), same)
    assert prev.resumed == {"tvlqr": [0, 1]} and [r["seed"] for r in prev.rows["tvlqr"]] == [0, 1]
    assert previous_run(tmp_path, replace(st, draws=1), same).resumed == {"tvlqr": [0]}  # only the seeds asked for
    said: list[str] = []
    assert previous_run(tmp_path, replace(st, per_interval=2), same, log=said.append).resumed == {}
    assert said and "other settings" in said[0]
    _write_run(tmp_path, rows, st, status="completed")
    assert previous_run(tmp_path, st, same).resumed == {}
