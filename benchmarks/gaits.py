"""Benchmarks of the gait work: one gait solve, and a library of 15 gaits.

``python -m benchmarks.gaits`` (also run by ``make bench`` through ``python -m benchmarks``)
measures, for the Table swimmer,

* one gait solve on the default grid and at twice its N, at 50 and 200 mT: the "dir+45" problem
  of the table specification (progress along the fastest gait's direction + 45°, free period)
  warm-started from the fastest gait, and the fastest gait at a fixed period from the
  sinusoid; each with the one-cycle CVODES re-simulation the solve includes, and the
  20-cycle verification (from the start state and from rest) timed apart;
* the library of the table specification (15 gaits) at 50 mT from a fixed sinusoid (the
  baseline search is not part of it): total, the reference gait (multi-start), the 14 others,
  and the share of the verification;

and checks the targets: one solve (with its one-cycle re-simulation) ≤ 2 s, the library ≤ 60 s.
Wall and CPU times are both recorded (the machine may be shared: compare CPU times).
``--quick`` runs tiny versions (a smoke run; timings mean nothing).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path as FsPath
from types import MappingProxyType
from typing import Any

from models.params import SwimmerParams
from models.swimmer import build_model
from ocp.files import atomic_write_text, to_json
from ocp.gait import DEFAULT_GAIT_GRID, CycleGuess, Gait, GaitProblem, GaitSolver, solve_entries, steady_orbit
from scenarios.gaits import load_spec

TARGET_SOLVE_S: float = 2.0
"""Target: one gait solve, one-cycle re-simulation included (s)."""
TARGET_LIBRARY_S: float = 60.0
"""Target: a library of 15 gaits (s)."""
BENCH_SPEC: str = "table"
"""The specification whose problems are measured."""
SINUSOID: Mapping[float, tuple[float, float]] = MappingProxyType({50.0: (1.35, 7.0), 200.0: (1.3, 3.0)})
"""Fixed initial sinusoid (β rad, P τ) per bound: the best of each bound's search (the
baselines of results/gaits/table_50mT and table_200mT), so that no search is timed."""
DEFAULT_OUT: str = "results/benchmark.json"


def _timed(fn: Callable[[], Any]) -> tuple[Any, float, float]:
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def _row(label: str, gait: Gait, wall: float, cpu: float) -> dict[str, Any]:
    st = gait.stats
    return {
        "case": label,
        "status": gait.status,
        "iterations": st.get("iterations"),
        "N": st.get("grid", {}).get("N"),
        "speed_um_per_s": gait.speed_um_per_s,
        "solve_wall_s": wall,
        "solve_cpu_s": cpu,
        "build_s": st.get("build_time_s"),
        "one_cycle_resim_error_ell": st.get("one_cycle_resim_error_ell"),
    }


def bench_one_solve(hmax_mT: float, N: int, log: Callable[[str], None]) -> list[dict[str, Any]]:
    """The two single solves at one bound and N (the NLPs built before timing)."""
    params = SwimmerParams.paper()
    model = build_model(params)
    tau = params.scales.time_s
    beta, P = SINUSOID[hmax_mT]
    orbit = steady_orbit(model, hmax_mT, beta, P * tau)
    solver = GaitSolver(model, hmax_mT, replace(DEFAULT_GAIT_GRID, N=N))
    for kind in ("speed_free", "speed_direction"):
        solver.nlp(kind)  # built once per library; timed in build_s, not in the solve
    guess = CycleGuess.from_sinusoid(orbit, N, params)
    cold = GaitProblem(params, hmax_mT, mode="speed", period_s=orbit.period_s, name="fastest-fixedP")
    g0, w0, c0 = _timed(lambda: solver.solve(cold, guess, verify=False))
    warm = GaitProblem(params, hmax_mT, mode="speed", direction_rad=g0.direction_rad + 0.7853981633974483, name="dir+45")
    g1, w1, c1 = _timed(lambda: solver.solve(warm, g0, verify=False))
    ver, wv, cv = _timed(lambda: solver.verified(g1, warm.delta, 20))
    rows = [_row(f"{hmax_mT:g} mT, N={N}: fastest at fixed P from the sinusoid", g0, w0, c0),
            _row(f"{hmax_mT:g} mT, N={N}: dir+45 from the fastest", g1, w1, c1)]
    rows[-1]["verification_wall_s"], rows[-1]["verification_cpu_s"] = wv, cv
    rows[-1]["verified"] = bool(ver.verified)
    rows[-1]["transient_from_rest_cycles"] = (ver.verification.get("from_rest") or {}).get("transient_cycles")
    for r in rows:
        log(f"  {r['case']:55s} {r['status']:16s} {r['iterations']:4d} it  wall {r['solve_wall_s']:.2f} s  cpu {r['solve_cpu_s']:.2f} s")
    log(f"  {'':55s} verification (20 cycles from start, from rest until agreeing): wall {wv:.2f} s  cpu {cv:.2f} s")
    return rows


def bench_library(hmax_mT: float, log: Callable[[str], None], names: Sequence[str] | None = None, N: int | None = None) -> dict[str, Any]:
    """The specification's gaits (or ``names``) solved and verified from a fixed sinusoid."""
    spec = load_spec(BENCH_SPEC).with_overrides(hmax_mT=hmax_mT)
    if N is not None:
        spec = replace(spec, grid=replace(spec.grid, N=N))
    model = build_model(spec.params)
    beta, P = SINUSOID[hmax_mT]
    orbit = steady_orbit(model, hmax_mT, beta, P * spec.params.scales.time_s)
    solver = GaitSolver(model, hmax_mT, spec.grid)
    gaits, wall, cpu = _timed(lambda: solve_entries(spec, orbit, names=list(names) if names else None, solver=solver, log=log))
    ver_cpu = sum(float((g.verification or {}).get("cpu_s", 0.0)) for g in gaits)
    ref = gaits[0]
    return {
        "hmax_mT": hmax_mT,
        "N": spec.grid.N,
        "gaits": len(gaits),
        "verified": sum(1 for g in gaits if g.verified),
        "wall_s": wall,
        "cpu_s": cpu,
        "verification_cpu_s": ver_cpu,
        "build_s": solver.build_time_s,
        "reference_multistart": list(ref.stats.get("multistart", [])),
        "reference_cpu_s": ref.stats.get("entry_cpu_s"),
        "others_cpu_s": sum(float(g.stats.get("entry_cpu_s", 0.0)) for g in gaits[1:]),
        "rows": [{"name": g.name, "status": g.status, "verified": bool(g.verified), "speed_um_per_s": g.speed_um_per_s,
                  "iterations": g.stats.get("iterations"), "cpu_s": g.stats.get("entry_cpu_s"),
                  "verification_cpu_s": (g.verification or {}).get("cpu_s")} for g in gaits],
    }


def run(quick: bool = False, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Every measurement; the JSON-ready results with the targets checked."""
    data: dict[str, Any] = {"meta": {"quick": quick, "loadavg_start": [round(v, 2) for v in os.getloadavg()],
                                     "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")}}
    t0 = time.perf_counter()
    log("one gait solve")
    if quick:
        data["one_solve"] = bench_one_solve(200.0, 12, log)
        log("library (quick: 2 gaits)")
        data["library"] = bench_library(200.0, log, names=["fastest", "dir+45"], N=12)
    else:
        rows = []
        for h in (50.0, 200.0):
            for N in (DEFAULT_GAIT_GRID.N, 2 * DEFAULT_GAIT_GRID.N):
                rows += bench_one_solve(h, N, log)
        data["one_solve"] = rows
        log("library of 15 gaits (50 mT, table specification)")
        data["library"] = bench_library(50.0, log)
    default = [r for r in data["one_solve"] if r["N"] == DEFAULT_GAIT_GRID.N] or data["one_solve"]
    worst = max(r["solve_cpu_s"] for r in default)
    lib = data["library"]
    data["targets"] = [
        {"target": f"one gait solve (N = {DEFAULT_GAIT_GRID.N}, one-cycle re-simulation included) <= {TARGET_SOLVE_S:g} s, CPU",
         "measured": worst, "unit": "s", "met": bool(worst <= TARGET_SOLVE_S)},
        {"target": f"library of {lib['gaits']} gaits, with their verification <= {TARGET_LIBRARY_S:g} s, CPU",
         "measured": lib["cpu_s"], "unit": "s", "met": bool(lib["cpu_s"] <= TARGET_LIBRARY_S)},
        {"target": f"library of {lib['gaits']} gaits, solves only (verification CPU subtracted) <= {TARGET_LIBRARY_S:g} s",
         "measured": lib["cpu_s"] - lib["verification_cpu_s"], "unit": "s", "met": bool(lib["cpu_s"] - lib["verification_cpu_s"] <= TARGET_LIBRARY_S)},
    ]
    data["meta"]["loadavg_end"] = [round(v, 2) for v in os.getloadavg()]
    data["meta"]["total_run_s"] = time.perf_counter() - t0
    return data


def format_report(data: dict[str, Any]) -> str:
    """The gait benchmark as text."""
    L = ["Gait benchmarks (CPU times; wall in brackets)"]
    for r in data["one_solve"]:
        line = f"  {r['case']:55s} {r['status']:16s} {r['iterations']:4d} it  {r['solve_cpu_s']:6.2f} s ({r['solve_wall_s']:.2f})"
        if "verification_cpu_s" in r:
            line += f"  + verification {r['verification_cpu_s']:.2f} s, transient from rest {r.get('transient_from_rest_cycles')} cycles"
        L.append(line)
    lib = data["library"]
    L.append(f"  library: {lib['gaits']} gaits at {lib['hmax_mT']:g} mT, N = {lib['N']}: {lib['cpu_s']:.1f} s CPU ({lib['wall_s']:.1f} wall), "
             f"of which the reference (multi-start) {lib['reference_cpu_s']:.1f} s, verification {lib['verification_cpu_s']:.1f} s; "
             f"{lib['verified']} verified")
    for t in data["targets"]:
        L.append(f"  [{'met' if t['met'] else 'MISSED'}] {t['target']}: {t['measured']:.3g} {t['unit']}")
    return "\n".join(L) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m benchmarks.gaits [--quick] [--out PATH]``: writes the "gaits" section of the
    benchmark JSON (merged into an existing file)."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.gaits", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes (seconds; timings meaningless)")
    ap.add_argument("--out", default=None, help=f"JSON to merge the 'gaits' section into (default {DEFAULT_OUT}; --quick: none)")
    args = ap.parse_args(argv)
    data = run(quick=args.quick, log=lambda s: print(s, flush=True))
    report = format_report(data)
    print()
    print(report, end="")
    out = args.out if args.out is not None else (None if args.quick else DEFAULT_OUT)
    if out is not None:
        data["report"] = report
        path = FsPath(out)
        merged = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
        merged["gaits"] = data
        atomic_write_text(path, to_json(merged))
        print(f"wrote the 'gaits' section of {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
