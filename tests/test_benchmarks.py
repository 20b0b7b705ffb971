"""The solver section of the benchmarks runs end to end at tiny N (``python -m benchmarks solver
--quick``), and the section registry dispatches.

No timing is asserted anywhere here (timings belong to ``make bench``, not to the test
suite). What is checked are numbers with an independent truth:

* the textbook reference (Opti, MX, explicit dynamics with inv(M)) and the product
  (implicit residual form, element-wise derivatives, scaled fields) transcribe the same
  NLP on the benchmark grid, so from the same rest guess they must reach the same
  objective; at these tiny N both converge to the same local optimum (checked through the
  fields as well), and 1e-6 relative is the benchmark's agreement criterion, far above the
  Ipopt tolerance (tol = 1e-8) of both;
* the benchmark's closed-form p_ref equals the product's Circle path (both are the same
  formula written twice, so agreement is to rounding, 1e-12 ℓ);
* the textbook's re-simulated error is computed by CVODES on its own fields: it must be
  finite and equal to the product's on the same optimum (1e-6 ℓ: both re-simulate the
  same piecewise-constant fields with rtol 1e-10, and the fields agree to ~1e-7).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path as FsPath

import numpy as np
import pytest

from benchmarks import figures, registry
from benchmarks.__main__ import main
from benchmarks.config import QUICK
from benchmarks.side_by_side import SAME_OPTIMUM_RTOL
from benchmarks.solver import format_report
from benchmarks.problem import BENCHMARK
from benchmarks.textbook import explicit_rhs
from models.swimmer import build_model

P_REF_TOL_ELL: float = 1e-12
"""Two writings of the same closed form agree to rounding (units ℓ)."""
RESIDUAL_TOL: float = 1e-10
"""|M R_{-θ} Ż − Y| for Ż from the textbook's inv(M): a 5×5 solve of an O(1) matrix in
double precision leaves ~1e-14; 1e-10 leaves room for conditioning near |α| → π."""
RESIM_AGREE_TOL_ELL: float = 1e-6
"""Re-simulated errors of two runs on the same optimum (units ℓ)."""
ALIAS_TIMEOUT_S: float = 120.0
"""Longest wait for a quick section in a child process (s; it takes a few)."""
FIELD_AGREE_TOL_H0: float = 1e-4
"""Optimal fields of the two formulations at the same optimum (units H₀; Ipopt tol 1e-8
on the scaled NLP leaves differences ~1e-7, the tolerance leaves room for scaling)."""


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("bench") / "benchmark.json"
    assert main(["solver", "--quick", "--out", str(out)]) == 0
    return json.loads(out.read_text(encoding="utf-8"))


def test_p_ref_matches_product_circle() -> None:
    t_tau = np.linspace(0.0, BENCHMARK.period_tau, 37)
    sc = BENCHMARK.params.scales
    product = BENCHMARK.path().sample(t_tau * sc.time_s) / sc.length_um
    assert np.max(np.abs(product - BENCHMARK.p_ref_nd(t_tau))) < P_REF_TOL_ELL
    # the benchmark problem's data: R = 0.2 ℓ, through the origin, heading +x, centre at (0, R)
    assert np.allclose(BENCHMARK.p_ref_nd(np.array([0.0, 25.0, 50.0])), [[0, 0], [0.2, 0.2], [0, 0.4]], atol=1e-15)


def test_textbook_dynamics_solve_the_model_residual() -> None:
    # Independent truth: the model's implicit form M(α) R_{−θ} Ż − Y(α, H) = 0, written
    # without any inverse, must hold for the textbook's explicit Ż = R_θ inv(M) Y.
    model = build_model(BENCHMARK.params)
    f = explicit_rhs(model)
    rng = np.random.default_rng(7)
    for _ in range(20):
        Z = np.concatenate([rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi, 1), rng.uniform(-3.0, 3.0, 2)])
        H = rng.uniform(-0.5, 0.5, 2)
        zdot = np.asarray(f(Z, H)).ravel()
        res = np.asarray(model.residual(Z, zdot, H)).ravel()
        assert np.max(np.abs(res)) < RESIDUAL_TOL


def test_quick_run_has_every_section(quick_run: dict) -> None:
    assert [r["grid"]["N"] for r in quick_run["scaling"] if r["grid"]["elements"] == 1 and not r["jit"]] == list(QUICK.scaling_N)
    assert {r["grid"]["N"] for r in quick_run["textbook"]} == set(QUICK.textbook_N)
    inits = {(r["case"], r["init"]) for r in quick_run["warm_starts"]}
    assert {i for _, i in inits} == {"rest", "explicit", "cascade"}
    assert len({c for c, _ in inits}) == 2
    assert len(quick_run["explicit"]) >= 1
    assert quick_run["targets"]
    assert "Targets" in quick_run["report"]
    assert format_report(quick_run) == quick_run["report"]


def test_textbook_and_product_reach_the_same_optimum(quick_run: dict) -> None:
    # the product with Ipopt, and with fatrop (same transcription, stage order), against the textbook
    same = [c for c in quick_run["comparison"] if c["same_discretisation"]]
    assert sorted(c["N"] for c in same if c["product_solver"] == "ipopt") == sorted(QUICK.textbook_N)
    assert sorted(c["N"] for c in same if c["product_solver"] == "fatrop") == sorted(QUICK.textbook_N)
    for c in same:
        assert c["objective_rel_diff"] <= SAME_OPTIMUM_RTOL, c
        if not c["product_jit"]:  # the benchmark compares the fields of the solve without jit
            assert c["max_field_diff_H0"] <= FIELD_AGREE_TOL_H0, c
        assert math.isfinite(c["textbook_resim_error_ell"])
        assert abs(c["textbook_resim_error_ell"] - c["product_resim_error_ell"]) <= RESIM_AGREE_TOL_ELL, c


def test_every_solve_succeeds_and_resimulates(quick_run: dict) -> None:
    for r in quick_run["scaling"] + quick_run["side_by_side"] + quick_run["textbook"] + quick_run["warm_starts"]:
        assert r["success"], r["status"]
        assert math.isfinite(r["resim_error_ell"])
        assert r["iterations"] > 0


# ---- the section registry -------------------------------------------------------------------
FAKE_SECTION: str = '''
import argparse


def add_options(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--n", type=int)


def run(quick: bool = False, n: int = 3) -> dict:
    return {"quick": quick, "n": n}


def format_report(data: dict) -> str:
    return f"fake section: n = {data['n']}\\n"
'''
"""A section module as the registry expects one: run, format_report and options of its own."""


@pytest.fixture()
def fake_sections(tmp_path: FsPath, monkeypatch: pytest.MonkeyPatch) -> dict:
    """The registry replaced by three sections: one that works, one whose module is not there,
    one whose module fails on a missing dependency of its own."""
    (tmp_path / "fake_bench_section.py").write_text(FAKE_SECTION, encoding="utf-8")
    (tmp_path / "broken_bench_section.py").write_text("import no_such_dependency_of_a_section\n", encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    sections = {
        "fake": registry.Section("fake", "fake_bench_section", "a fake", str(tmp_path / "fake.json")),
        "shared": registry.Section("shared", "fake_bench_section", "a fake sharing the file", str(tmp_path / "fake.json"), key="shared"),
        "ghost": registry.Section("ghost", "no_such_bench_section", "not in this checkout", str(tmp_path / "ghost.json")),
        "broken": registry.Section("broken", "broken_bench_section", "fails to import", str(tmp_path / "broken.json"), default=False),
    }
    monkeypatch.setattr(registry, "SECTIONS", tuple(sections.values()))
    return sections


def test_sections_run_by_name_with_their_own_options(fake_sections: dict) -> None:
    out = FsPath(fake_sections["fake"].out)
    assert main(["fake", "--n", "5"]) == 0
    assert json.loads(out.read_text(encoding="utf-8")) == {"quick": False, "n": 5, "report": "fake section: n = 5\n"}
    # the shared entry is written into the same file; rewriting the owner keeps it
    assert main(["shared", "--n", "7"]) == 0
    assert main(["fake"]) == 0  # no options given: run's own defaults
    data = json.loads(out.read_text(encoding="utf-8"))
    assert data["n"] == 3 and data["shared"]["n"] == 7
    # --quick writes nothing unless --out says where
    assert main(["fake", "--quick", "--n", "9"]) == 0
    assert json.loads(out.read_text(encoding="utf-8"))["n"] == 3


def test_missing_section_module_is_skipped(fake_sections: dict, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 0  # the default set: fake, shared and ghost (broken is not a default)
    printed = capsys.readouterr().out
    assert "ghost: no_such_bench_section is not in this checkout; skipped" in printed
    assert not FsPath(fake_sections["ghost"].out).exists()
    assert main(["--list"]) == 0
    listing = capsys.readouterr().out
    assert "(module missing in this checkout)" in listing
    assert "its module fails to import: No module named 'no_such_dependency_of_a_section'" in listing


def test_an_error_inside_a_section_module_is_not_hidden(fake_sections: dict) -> None:
    with pytest.raises(ModuleNotFoundError, match="no_such_dependency_of_a_section"):
        main(["broken"])


@pytest.mark.parametrize("argv", [["nope"], ["fake", "ghost", "--n", "2"], ["fake", "shared", "--out", "x.json"], ["fake", "--m", "1"]])
def test_bad_command_lines_stop_with_a_usage_error(fake_sections: dict, argv: list[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2


def test_registry_names_every_section_and_longrange_has_no_quick() -> None:
    assert registry.names() == ["solver", "sweeps", "gaits", "figures", "propagate", "longrange", "execution"]
    assert "longrange" not in [s.name for s in registry.default_sections(quick=True)]
    with pytest.raises(SystemExit):
        main(["longrange", "--quick"])
    with pytest.raises(ValueError, match="unknown benchmark section 'nope'"):
        registry.get("nope")


def test_figures_section_draws_the_demo_gif_once_per_frame(tmp_path: FsPath) -> None:
    # the committed demo plan (results/rescue_line/ocp); one full Agg draw per GIF: the axes once, the frames blitted
    out = tmp_path / "figures.json"
    assert main(["figures", "--quick", "--out", str(out)]) == 0
    fig = json.loads(out.read_text(encoding="utf-8"))["figures"]
    assert fig["animate"]["gif_frames"] == fig["animate"]["n_frames"] == figures.QUICK_FRAMES
    assert fig["animate"]["gif_size_px"] == [400, 320]
    assert fig["animate"]["agg_draws_per_gif"] == 1


def test_module_alias_runs_the_section(tmp_path: FsPath) -> None:
    # python -m benchmarks.figures is python -m benchmarks figures
    out = tmp_path / "alias.json"
    run = subprocess.run([sys.executable, "-m", "benchmarks.figures", "--quick", "--out", str(out)], capture_output=True, text=True,
                         env={**os.environ, "MPLBACKEND": "Agg"}, cwd=FsPath(__file__).resolve().parent.parent, timeout=ALIAS_TIMEOUT_S, check=False)
    assert run.returncode == 0, run.stderr
    assert json.loads(out.read_text(encoding="utf-8"))["figures"]["animate"]["n_frames"] == figures.QUICK_FRAMES
