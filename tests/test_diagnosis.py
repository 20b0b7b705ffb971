"""Failures that say why (ocp.diagnosis, solve's budget and diagnosis, the command line).

Truths used: the hard circle of tests/data/hard_circle.toml (radius 3 um counter-clockwise at
alpha0 = 3 pi/4, tube 0.5 um, N = 120) is known not to converge in tens of minutes (the
issue that asked for a wall budget measured > 20 min on 2 cores); under a budget of seconds
it must end with exit 1, a one-line reason with the diagnosis, and its best iterate saved
and labelled. The reported tube violation is recomputed here through a second code path:
the distance of the iterate's collocation states (the saved Solution's polynomial) to the
path, minus the tube radius.
"""

from __future__ import annotations

import json
from pathlib import Path as FsPath

import numpy as np
import pytest

from ocp import diagnosis
from ocp.nlp import BUDGET_STATUS
from ocp.solution import Solution
from scenarios.__main__ import EXIT_SOLVER_FAILED, main
from scenarios.registry import load_file

HARD = FsPath(__file__).resolve().parent / "data" / "hard_circle.toml"
BUDGET_S: str = "8"
"""The command's wall budget in the test (s)."""
QUICK_RELAX_ITER: int = 40
"""Iterations of each loosened coarse solve in the test (the product allows RELAX_MAX_ITER):
the test checks that the diagnosis is made and said, not which loosening solves."""


def test_budget_ends_the_hard_circle_with_a_diagnosis_and_the_best_iterate(
    tmp_path: FsPath, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(diagnosis, "RELAX_MAX_ITER", QUICK_RELAX_ITER)
    out = tmp_path / "out"
    code = main(["solve", str(HARD), "--out", str(out), "--no-gif", "--quiet", "--budget", BUDGET_S])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_SOLVER_FAILED and len(err) == 1, err
    assert BUDGET_STATUS in err[0] and "--budget" in err[0] and "on 20 intervals the problem as posed" in err[0]
    folder = out / "hard_circle"
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["status"] == "ocp_failed" and summary["methods"]["ocp"]["status"] == BUDGET_STATUS
    kept = Solution.load(folder / "ocp_failed")
    st = kept.stats
    assert st["iterate"] == "last" or st["iterate"].startswith("least infeasible")
    rows = st["diagnosis"]["relaxations"]
    assert rows[0]["change"] == "as posed" and {r["change"].split()[0] for r in rows} >= {"eps", "T", "delta"}
    # the tube violation, recomputed from the saved iterate at its collocation points (where
    # the tube rows are): the saved collocation polynomial against the path sampled by numpy
    tube = [v for v in st["violations"] if v["family"] == "tube"]
    assert tube, st["violations"]
    sc = load_file(HARD)
    tau = np.asarray(kept.collocation["tau"], dtype=float)[1:]
    t_c = (kept.t[:-1, None] + tau[None, :] * np.diff(kept.t)[:, None]).ravel()
    dist = np.linalg.norm(kept.sample(t_c)[:, :2] - sc.path.sample(t_c), axis=1)
    excess = float(np.max(dist)) - sc.ocp.problem["eps_um"]
    assert tube[0]["amount"] == pytest.approx(excess, rel=1e-6)
