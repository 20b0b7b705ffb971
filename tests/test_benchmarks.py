"""The benchmark runs end to end at tiny N (``python -m benchmarks --quick``).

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

import numpy as np
import pytest

from benchmarks.__main__ import QUICK, SAME_OPTIMUM_RTOL, format_report, main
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
FIELD_AGREE_TOL_H0: float = 1e-4
"""Optimal fields of the two formulations at the same optimum (units H₀; Ipopt tol 1e-8
on the scaled NLP leaves differences ~1e-7, the tolerance leaves room for scaling)."""


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("bench") / "benchmark.json"
    assert main(["--quick", "--out", str(out)]) == 0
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
