"""Re-simulation speed: the propagator (models.propagate) against CVODES (models.simulate).

``python -m benchmarks propagate`` (the section of :mod:`benchmarks.registry`) or
``python -m benchmarks.propagate`` re-simulates three committed results with both:

* ``long_line``: the 10 ℓ move, ``results/long_line/longrange.csv``, 36 635 lab-frame field
  rows held piecewise constant over 8 032 τ (the issue's case: CVODES restarts at every
  switch);
* ``circle``: the circle scenario's plan, ``results/circle/ocp.csv``, body frame;
* ``gait``: the fastest 50 mT gait (``results/gaits/table_50mT/fastest.csv``) repeated 20
  cycles in the lab, cycle k rotated by k times its turn, as the gait verification runs it.

Per case: the reference, CVODES at rtol 1e-12 (computed once, CPU recorded); CVODES at rtol
1e-10 (the verdict's) and 1e-6; the propagator compiled (library loaded from the on-disk
cache, as every run after the first on a machine) and interpreted. For each: CPU
(``time.process_time``), wall, the largest distance of the tracked point from the
reference's (μm), the largest state error (ℓ and rad), and for the propagator its own
error estimate. Set-up: the stepping Functions of one frame generated and compiled into an
empty cache folder (cold: wall, and the compiler's CPU as a child process), then loaded from
it (warm), and the stiffness bound (once per swimmer and process); the cases run after it. Targets: long_line re-simulated in ≤ 2 s CPU with the propagator's error ≤ 1 nm.
``--quick`` runs the first 40 rows of each case and compiles one frame (seconds; timings
meaningless). Results go to
``results/benchmark_propagate.json`` (full runs only, or ``--out``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path as FsPath
from typing import Any

import casadi as ca
import numpy as np

from models.compile import CACHE_ENV
from models.frames import body_to_lab
from models.params import SwimmerParams
from models.propagate import propagate_nd
from models.simulate import simulate_nd
from models.stepping import chunk_functions, clear_caches, stiffness
from models.swimmer import SwimmerModel, build_model
from ocp.files import atomic_write_text, to_json

DEFAULT_OUT: str = "results/benchmark_propagate.json"
"""Where a full run writes its figures."""
RESULTS: FsPath = FsPath("results")
"""The committed results the cases are read from (relative to the working directory)."""
REFERENCE_RTOL: float = 1e-12
"""CVODES tolerance of the reference (absolute: 100× smaller)."""
CVODES_RTOLS: tuple[float, ...] = (1e-10, 1e-6)
"""CVODES tolerances compared: the verdict's, and the loosest the issue measured."""
GAIT_CYCLES: int = 20
"""Cycles of the gait case (as the gait verification runs them)."""
QUICK_ROWS: int = 40
"""Field rows of each case in --quick."""
TARGET_CPU_S: float = 2.0
"""Target: long_line re-simulated in at most this CPU time (s) ..."""
TARGET_ERROR_UM: float = 1e-3
"""... with the propagator's error (its estimate and its true error) at most 1 nm."""
NM_PER_UM: float = 1e3
"""Nanometres per micrometre."""


def _rows(name: str) -> np.ndarray:
    return np.loadtxt(RESULTS / name, delimiter=",", skiprows=1)


def _nd(params: SwimmerParams, t_s: np.ndarray, Z0_phys: np.ndarray, H_mT: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    sc = params.scales
    Z0 = np.asarray(Z0_phys, dtype=float).copy()
    Z0[:2] /= sc.length_um
    return t_s / sc.time_s, Z0, H_mT / sc.field_mT


def cases(params: SwimmerParams, rows: int | None = None) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, str]]:
    """name → (t τ, Z0, field rows H₀, frame) of the benchmark's cases (``rows``: the first
    that many field rows of each)."""
    out: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, str]] = {}
    cut = slice(None) if rows is None else slice(0, rows + 1)
    d = _rows("long_line/longrange.csv")[cut]
    out["long_line"] = (*_nd(params, d[:, 0], d[0, 1:6], d[:-1, 8:10]), "lab")
    d = _rows("circle/ocp.csv")[cut]
    out["circle"] = (*_nd(params, d[:, 0], d[0, 1:6], d[:-1, 6:8]), "body")
    d = _rows("gaits/table_50mT/fastest.csv")
    lib = json.loads((RESULTS / "gaits/table_50mT/library.json").read_text(encoding="utf-8"))
    turn = next(g["turn_rad"] for g in lib["gaits"] if g["name"] == "fastest")
    period = d[-1, 0]
    t = np.concatenate([[0.0]] + [k * period + d[1:, 0] for k in range(GAIT_CYCLES)])
    H = np.vstack([body_to_lab(d[:-1, 8:10], k * turn) for k in range(GAIT_CYCLES)])
    out["gait"] = (*_nd(params, t[cut], d[0, 1:6], H[: None if rows is None else rows]), "lab")
    return out


def _timed(f: Callable[[], Any]) -> tuple[Any, float, float]:
    c0, w0 = time.process_time(), time.perf_counter()
    res = f()
    return res, time.process_time() - c0, time.perf_counter() - w0


def _errors(Z: np.ndarray, ref: np.ndarray, length_um: float) -> dict[str, float]:
    return {
        "max_error_um": float(np.max(np.hypot(Z[:, 0] - ref[:, 0], Z[:, 1] - ref[:, 1]))) * length_um,
        "max_state_error": float(np.max(np.abs(Z - ref))),
    }


def bench_case(model: SwimmerModel, name: str, case: tuple, log: Callable[[str], None], interpreted: bool = True) -> dict[str, Any]:
    """Every method on one case, against the reference."""
    t, Z0, H, frame = case
    ell = model.params.scales.length_um
    log(f"{name}: {H.shape[0]} intervals over {t[-1] - t[0]:.1f} τ, {frame} frame")
    ref, cpu, wall = _timed(lambda: simulate_nd(model, Z0, t, H, frame=frame, rtol=REFERENCE_RTOL, atol=REFERENCE_RTOL * 1e-2))
    rows: list[dict[str, Any]] = [{"method": f"cvodes rtol {REFERENCE_RTOL:g} (reference)", "cpu_s": cpu, "wall_s": wall, "status": ref.status}]
    log(f"  reference: {cpu:.2f} s CPU")
    for rtol in CVODES_RTOLS:
        res, cpu, wall = _timed(lambda r=rtol: simulate_nd(model, Z0, t, H, frame=frame, rtol=r, atol=r * 1e-2))
        rows.append({"method": f"cvodes rtol {rtol:g}", "cpu_s": cpu, "wall_s": wall, "status": res.status, **_errors(res.Z, ref.Z, ell)})
    variants = [("propagate (jit, cache loaded)", True)] + ([("propagate (interpreted)", False)] if interpreted else [])
    for label, jit in variants:
        res, cpu, wall = _timed(lambda j=jit: propagate_nd(model, Z0, t, H, frame=frame, jit=j))
        rows.append({
            "method": label, "cpu_s": cpu, "wall_s": wall, "status": res.status, **_errors(res.Z, ref.Z, ell),
            "error_estimate_um": res.error_point * ell, "error_estimate_state": res.error_estimate,
            "jit": res.jit, "substeps": res.stats["substeps"], "passes": res.stats["passes"],
        })
    for r in rows[1:]:
        est = f", estimate {r['error_estimate_um'] * NM_PER_UM:.3g} nm" if "error_estimate_um" in r else ""
        log(f"  {r['method']:<30s} {r['cpu_s']:7.2f} s CPU {r['wall_s']:7.2f} s wall, error {r['max_error_um'] * NM_PER_UM:.3g} nm{est}")
    return {"case": name, "intervals": int(H.shape[0]), "horizon_tau": float(t[-1] - t[0]), "frame": frame, "runs": rows}


def bench_compile(model: SwimmerModel, frame: str, log: Callable[[str], None]) -> dict[str, Any]:
    """Cold (empty cache folder) and warm (loaded from it) set-up of the compiled Functions."""
    saved = os.environ.get(CACHE_ENV)
    out: dict[str, Any] = {"frame": frame}
    try:
        with tempfile.TemporaryDirectory(prefix="bench_propagate_") as tmp:
            os.environ[CACHE_ENV] = tmp
            for label in ("cold", "warm"):
                clear_caches()
                ch0 = os.times()
                funcs, cpu, wall = _timed(lambda: chunk_functions(model, frame, True))
                ch1 = os.times()
                child = (ch1.children_user + ch1.children_system) - (ch0.children_user + ch0.children_system)
                out[label] = {"wall_s": wall, "cpu_s": cpu, "compiler_cpu_s": child, "note": funcs.note, "compiled": funcs.compiled}
                log(f"  compile {label}: {wall:.2f} s wall, {cpu:.2f} s CPU here + {child:.2f} s in the compiler ({funcs.note})")
    finally:
        if saved is None:
            os.environ.pop(CACHE_ENV, None)
        else:
            os.environ[CACHE_ENV] = saved
        clear_caches()
    return out


def check_targets(data: dict[str, Any]) -> list[dict[str, Any]]:
    """The issue's target on long_line (a full run only)."""
    long = next((c for c in data["cases"] if c["case"] == "long_line"), None)
    if long is None or data["meta"]["quick"]:
        return []
    r = next(r for r in long["runs"] if r["method"].startswith("propagate (jit"))
    ok = r["cpu_s"] <= TARGET_CPU_S and max(r["error_estimate_um"], r["max_error_um"]) <= TARGET_ERROR_UM
    return [{
        "target": f"long_line re-simulated in <= {TARGET_CPU_S:g} s CPU at the propagator's error <= 1 nm",
        "measured_cpu_s": r["cpu_s"], "error_estimate_nm": r["error_estimate_um"] * NM_PER_UM,
        "true_error_nm": r["max_error_um"] * NM_PER_UM, "met": bool(ok),
    }]


def run(quick: bool = False, log: Callable[[str], None] = print) -> dict[str, Any]:
    """All cases and the compile times; JSON-ready."""
    params = SwimmerParams.paper()
    model = build_model(params)
    data: dict[str, Any] = {"meta": {
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "quick": quick, "casadi": ca.__version__,
        "python": platform.python_version(), "cpu_count": os.cpu_count(),
        "loadavg_start": [round(v, 2) for v in os.getloadavg()],
    }}
    data["compile"] = [bench_compile(model, frame, log) for frame in (("lab",) if quick else ("lab", "body"))]
    for frame in ("lab", "body"):  # set up as on every run after the first in a process
        _, cpu, _ = _timed(lambda f=frame: stiffness(model, f))
        data["compile"].append({"frame": frame, "stiffness_bound_cpu_s": cpu})
        log(f"  stiffness bound ({frame}): {cpu:.3f} s CPU, once per swimmer and process")
        chunk_functions(model, frame, True)
    data["cases"] = [bench_case(model, name, case, log, interpreted=True)
                     for name, case in cases(params, QUICK_ROWS if quick else None).items()]
    data["targets"] = check_targets(data)
    data["meta"]["loadavg_end"] = [round(v, 2) for v in os.getloadavg()]
    return data


def format_report(data: dict[str, Any]) -> str:
    """The figures as text tables (one per case, then the set-up and the target)."""
    L = ["Re-simulation: the propagator (models.propagate) against CVODES (models.simulate)"]
    for case in data["cases"]:
        L.append(f"{case['case']}: {case['intervals']} intervals over {case['horizon_tau']:.1f} τ, {case['frame']} frame")
        L.append(f"  {'method':<34s} {'CPU s':>8s} {'wall s':>8s} {'error nm':>10s} {'estimate nm':>12s}")
        for r in case["runs"]:
            err = f"{r['max_error_um'] * NM_PER_UM:10.3g}" if "max_error_um" in r else f"{'-':>10s}"
            est = f"{r['error_estimate_um'] * NM_PER_UM:12.3g}" if "error_estimate_um" in r else f"{'':>12s}"
            L.append(f"  {r['method']:<34s} {r['cpu_s']:8.2f} {r['wall_s']:8.2f} {err} {est}")
    for c in data["compile"]:
        for label in ("cold", "warm"):
            if label in c:
                x = c[label]
                L.append(f"  compile {c['frame']} {label}: {x['wall_s']:.2f} s wall, {x['compiler_cpu_s']:.2f} s CPU in the compiler ({x['note']})")
        if "stiffness_bound_cpu_s" in c:
            L.append(f"  stiffness bound {c['frame']}: {c['stiffness_bound_cpu_s']:.3f} s CPU")
    for t in data["targets"]:
        L.append(f"  [{'met' if t['met'] else 'MISSED'}] {t['target']}: {t['measured_cpu_s']:.2f} s CPU, "
                 f"estimate {t['error_estimate_nm']:.3g} nm, true {t['true_error_nm']:.3g} nm")
    return "\n".join(L) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m benchmarks.propagate [--quick] [--out PATH]``."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.propagate", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"the first {QUICK_ROWS} rows of each case (timings meaningless)")
    ap.add_argument("--out", default=None, help=f"JSON output (default {DEFAULT_OUT}; --quick writes nothing unless given)")
    args = ap.parse_args(argv)
    data = run(quick=args.quick, log=lambda s: print(s, flush=True))
    report = format_report(data)
    print(report, end="")
    out = args.out if args.out is not None else (None if args.quick else DEFAULT_OUT)
    if out is not None:
        data["report"] = report
        atomic_write_text(FsPath(out), to_json(data))
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
