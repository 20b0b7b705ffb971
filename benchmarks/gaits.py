"""Benchmarks of the gait work: one gait solve, and a library of 15 gaits.

The section ``gaits`` of ``python -m benchmarks`` (``make bench``; ``python -m benchmarks gaits``,
or ``python -m benchmarks.gaits``, runs it alone) measures, for the Table swimmer,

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
``--quick`` runs tiny versions (a smoke run; timings mean nothing). The figures go to the
"gaits" entry of ``results/benchmark.json`` (:mod:`benchmarks.registry`).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace
from types import MappingProxyType
from typing import Any

from benchmarks import core
from benchmarks.core import Log, timed
from models.params import SwimmerParams
from models.swimmer import build_model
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


def bench_one_solve(hmax_mT: float, N: int, log: Log) -> list[dict[str, Any]]:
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
    g0, w0, c0 = timed(lambda: solver.solve(cold, guess, verify=False))
    warm = GaitProblem(params, hmax_mT, mode="speed", direction_rad=g0.direction_rad + 0.7853981633974483, name="dir+45")
    g1, w1, c1 = timed(lambda: solver.solve(warm, g0, verify=False))
    ver, wv, cv = timed(lambda: solver.verified(g1, warm.delta, 20))
    rows = [_row(f"{hmax_mT:g} mT, N={N}: fastest at fixed P from the sinusoid", g0, w0, c0),
            _row(f"{hmax_mT:g} mT, N={N}: dir+45 from the fastest", g1, w1, c1)]
    rows[-1]["verification_wall_s"], rows[-1]["verification_cpu_s"] = wv, cv
    rows[-1]["verified"] = bool(ver.verified)
    rows[-1]["transient_from_rest_cycles"] = (ver.verification.get("from_rest") or {}).get("transient_cycles")
    for r in rows:
        log(f"  {r['case']:55s} {r['status']:16s} {r['iterations']:4d} it  wall {r['solve_wall_s']:.2f} s  cpu {r['solve_cpu_s']:.2f} s")
    log(f"  {'':55s} verification (20 cycles from start, from rest until agreeing): wall {wv:.2f} s  cpu {cv:.2f} s")
    return rows


def bench_library(hmax_mT: float, log: Log, names: Sequence[str] | None = None, N: int | None = None) -> dict[str, Any]:
    """The specification's gaits (or ``names``) solved and verified from a fixed sinusoid."""
    spec = load_spec(BENCH_SPEC).with_overrides(hmax_mT=hmax_mT)
    if N is not None:
        spec = replace(spec, grid=replace(spec.grid, N=N))
    model = build_model(spec.params)
    beta, P = SINUSOID[hmax_mT]
    orbit = steady_orbit(model, hmax_mT, beta, P * spec.params.scales.time_s)
    solver = GaitSolver(model, hmax_mT, spec.grid)
    gaits, wall, cpu = timed(lambda: solve_entries(spec, orbit, names=list(names) if names else None, solver=solver, log=log))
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


def run(quick: bool = False, log: Log = core.log) -> dict[str, Any]:
    """Every measurement; the JSON-ready results with the targets checked."""
    data: dict[str, Any] = {"meta": {"quick": quick, "loadavg_start": core.loadavg(), "date": core.now()}}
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
    data["meta"]["loadavg_end"] = core.loadavg()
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


__all__ = ["bench_library", "bench_one_solve", "format_report", "run"]


if __name__ == "__main__":  # python -m benchmarks.gaits: the same as python -m benchmarks gaits
    from benchmarks.__main__ import main

    sys.exit(main(["gaits", *sys.argv[1:]]))
