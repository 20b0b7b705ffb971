"""Tables and targets: the target records every section may use, and the solver section's tables
and targets (:func:`check_targets`).

The solver section's tables are
:func:`format_tables` (its ``format_report`` adds the speed part's). A target is a record {target, measured, unit, met, before, before_what, limited_by, rows}: the
figure of this run ("measured", the product as it is now) beside the old behaviour measured in
the same run ("before"), and what limits the figure.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from benchmarks.config import RunConfig
from benchmarks.core import MS_PER_S, fmt, ratio
from benchmarks.problem import BENCHMARK
from benchmarks.side_by_side import SAME_OPTIMUM_RTOL

TARGET_SOLVE_S: float = 1.0
"""Target: the benchmark problem from rest to a verified optimum (re-simulated error ≤ 1e-3 ℓ)
in at most this wall time (s): build + solve + re-simulation."""
TARGET_PER_ITER_SPEEDUP: float = 15.0
"""Target: the product's time per iteration is at least this many times below the textbook's."""
TARGET_SCALING_RATIO: float = 18.0
"""Target: per-iteration time at N = 1600 is at most this many times that at N = 100
(linear is 16)."""
TARGET_LARGE_N_S: float = 20.0
"""Target: the benchmark problem at N = 1600 solved to convergence in at most this wall time (s)."""
TARGET_EXPLICIT_S: float = 0.050
"""Target: the explicit method integrates a full scenario in at most this wall time (s)."""
REFERENCE_N: int = 100
"""N of the full run's targets at the textbook N (the quick run uses its own verified N)."""
AUTO_ORDERING: int = 7
"""MUMPS's automatic pivot order (Ipopt's mumps_pivot_order default): the product's cascade."""
Row = dict[str, Any]
"""A table row or a result record."""


# ---- targets of every section -------------------------------------------------------------
def target(target: str, measured: float, unit: str, met: bool, before: float | None = None, before_what: str = "",
           limited_by: str = "", rows: dict[str, Any] | None = None) -> Row:
    """A target record (see the module docstring)."""
    return {"target": target, "measured": measured, "unit": unit, "met": bool(met), "before": before, "before_what": before_what,
            "limited_by": limited_by, "rows": rows or {}}


def target_lines(targets: list[Row]) -> list[str]:
    """Each target met or missed, with its "before" and, when missed, what limits it."""
    L = []
    for t in targets:
        before = f" (before: {fmt(t.get('before'), '.3g')} {t['unit']}, {t.get('before_what', '')})" if t.get("before") is not None else ""
        L.append(f"  [{'met' if t['met'] else 'MISSED'}] {t['target']}: {fmt(t['measured'], '.3g')} {t['unit']}{before}")
        if t.get("limited_by") and not t["met"]:
            L.append(f"        limited by: {t['limited_by']}")
    return L


# ---- the solver section's targets ---------------------------------------------------------
def _target_verified(sp: Row, n_ref: int) -> list[Row]:
    """1. a verified optimum from rest."""
    vf = [r for r in sp.get("verified_from_rest", []) if r["fresh_process"]]
    old = next((r for r in vf if "old path" in r["label"]), None)
    new = [r for r in vf if "old path" not in r["label"] and r["verified"]]
    if not new:
        return []
    best = min(new, key=lambda r: r["wall_s"])
    solve_s = best.get("solve_s") or math.nan
    limit = (f"{best['label']}: {best['iterations_all']} Ipopt iterations, the last round's solve {solve_s:.2f} s, build "
             f"{best.get('build_s') or math.nan:.2f} s, the rest (earlier rounds, one-step checks, verdict) "
             f"{best['wall_s'] - solve_s - (best.get('build_s') or 0.0):.2f} s; the first solve from rest needs 30-60 "
             "iterations of 15-25 ms (the KKT factorisations, see the per-iteration profile)")
    return [target(f"benchmark N={n_ref} from rest to a verified optimum (re-simulated <= 1e-3 l) in <= {TARGET_SOLVE_S:g} s wall, "
                   "build + solve + re-simulation, a fresh process", best["wall_s"], "s", best["wall_s"] <= TARGET_SOLVE_S,
                   None if old is None else old["wall_s"], "" if old is None else old["label"], limit,
                   {"after": best["label"], "after_n_variables": best["n_variables"], "before_verified": None if old is None else old["verified"]})]


def _target_speedup(data: Row, n_ref: int) -> list[Row]:
    """2. per-iteration speed-up against the textbook, at equal objective."""
    cmp = [c for c in data.get("comparison", []) if c["N"] == n_ref and c["same_discretisation"]]
    old_c = next((c for c in cmp if not c["product_jit"] and c.get("product_solver", "ipopt") == "ipopt"), None)
    equal = [c for c in cmp if c["objective_rel_diff"] <= SAME_OPTIMUM_RTOL
             or c.get("textbook_from_product_optimum", {}).get("rel_diff_to_product", 1.0) <= SAME_OPTIMUM_RTOL]
    if not equal:
        return []
    best_c = max(equal, key=lambda c: c["speedup_per_iter"])
    prof = data.get("profile", {}).get("product_jit", {})
    la = prof.get("linear_algebra_ms_per_iter_cpu")
    limit = (f"{best_c['product_grid']}: the KKT factorisations (MUMPS, ~2 per iteration with inertia corrections"
             + (f"; {la:.1f} of {prof.get('ms_per_iter_cpu', math.nan):.1f} ms/it CPU in the linear algebra with jit" if la else "")
             + "); fatrop's Riccati recursion is 1.5-2x cheaper; 15x needs a smaller KKT (condensed collocation states)")
    return [target(f"N={n_ref} benchmark grid: time per iteration >= {TARGET_PER_ITER_SPEEDUP:g}x below the textbook, wall, at equal objective",
                   best_c["speedup_per_iter"], "x", best_c["speedup_per_iter"] >= TARGET_PER_ITER_SPEEDUP,
                   None if old_c is None else old_c["speedup_per_iter"], "" if old_c is None else old_c["product_grid"], limit,
                   {"after": best_c["product_grid"]})]


def _target_large_n(cfg: RunConfig, data: Row, sp: Row) -> list[Row]:
    """3. N = 1600 to convergence."""
    n_big = cfg.speed.cascade_N
    casc = next((r for r in sp.get("cascade", []) if r.get("mumps_pivot_order") == AUTO_ORDERING), None)
    rest_big = next((r for r in data.get("scaling", []) if r["grid"]["N"] == n_big and r["grid"]["elements"] == 1 and not r.get("jit")), None)
    if casc is None:
        return []
    lv = casc.get("cascade", [])
    limit = ("the levels' solves: " + ", ".join(f"N={x['N']} {x['iterations']} it {x.get('solve_time_s') or math.nan:.1f} s" for x in lv)
             + "; the finest level's iterations cost ~0.3-0.6 s each (MUMPS grows faster than N)")
    return [target(f"benchmark grid N={n_big} solved to convergence in <= {TARGET_LARGE_N_S:g} s wall (init='auto': the cascade)",
                   casc["wall_s"], "s", casc["success"] and casc["wall_s"] <= TARGET_LARGE_N_S,
                   None if rest_big is None else rest_big.get("call_s"),
                   "" if rest_big is None else f"rest start: {rest_big['status']} after {rest_big.get('iterations')} it", limit,
                   {"after_objective": casc["objective"], "before_objective": None if rest_big is None else rest_big.get("objective")})]


def _target_scaling(cfg: RunConfig, data: Row, sp: Row) -> list[Row]:
    """4. per-iteration growth from N = 100 to 1600."""
    pi = sp.get("per_iteration", [])
    lo, hi = (min(cfg.speed.per_iter_N), max(cfg.speed.per_iter_N)) if pi else (0, 0)
    ratios: dict[str, dict[int, Row]] = {}
    for r in pi:
        key = r["solver"] + ("" if r["solver"] == "fatrop" else f" ordering {r['mumps_pivot_order']}")
        ratios.setdefault(key, {})[r["N"]] = r
    growth = {k: ratio(v[hi]["ms_per_iter_cpu"], v[lo]["ms_per_iter_cpu"]) for k, v in ratios.items() if lo in v and hi in v}
    prof = {p["grid"]["N"]: p for p in data.get("scaling_profile", []) if "ms_per_iter_cpu" in p and not p.get("extra_ipopt")}
    before = ratio(prof[hi]["ms_per_iter_cpu"], prof[lo]["ms_per_iter_cpu"]) if lo in prof and hi in prof else None
    if not growth:
        return []
    k_best = min(growth, key=lambda k: growth[k])
    r_lo, r_hi = ratios[k_best][lo], ratios[k_best][hi]
    ev = ratio(r_hi["evaluations_ms_per_iter_cpu"], r_lo["evaluations_ms_per_iter_cpu"])
    rest_r = ratio(r_hi["rest_ms_per_iter_cpu"], r_lo["rest_ms_per_iter_cpu"])
    limit = (f"{k_best}: evaluations grow {ev:.1f}x, the solver's linear algebra {rest_r:.1f}x (MUMPS's fill-in grows faster "
             f"than N with its automatic ordering; AMD and fatrop's Riccati recursion are near linear); all variants: "
             + ", ".join(f"{k} {g:.1f}x" for k, g in growth.items()))
    return [target(f"per-iteration CPU at N={hi} <= {TARGET_SCALING_RATIO:g}x that at N={lo} (first {cfg.speed.per_iter_iters} iterations from rest, jit)",
                   growth[k_best], "x", growth[k_best] <= TARGET_SCALING_RATIO, before, "product options without jit (the old path)", limit,
                   {"after": k_best, "all": growth})]


def _targets_explicit(data: Row) -> list[Row]:
    """5. the explicit method on each scenario."""
    out = []
    for e in data.get("explicit", []):
        full = e["status"] == "completed"
        what = "full" if full else "stops at " + format(e["t_stop_tau"], ".1f") + " tau: " + e["status"]
        out.append(target(f"explicit method, scenario {e['scenario']} ({what}), integration <= {TARGET_EXPLICIT_S * MS_PER_S:g} ms",
                          e["integration_s"] * MS_PER_S, "ms", e["integration_s"] <= TARGET_EXPLICIT_S,
                          limited_by="" if e["integration_s"] <= TARGET_EXPLICIT_S else "CVODES steps of the closed loop"))
    return out


def check_targets(cfg: RunConfig, data: Row) -> list[Row]:
    """The solver section's targets, met or missed. Wall times are the targets' own; CPU figures
    are in the sections."""
    sp = data.get("speed", {})
    n_ref = REFERENCE_N if not cfg.quick else cfg.speed.verified_N
    return (_target_verified(sp, n_ref) + _target_speedup(data, n_ref) + _target_large_n(cfg, data, sp)
            + _target_scaling(cfg, data, sp) + _targets_explicit(data))


# ---- the solver section's tables ----------------------------------------------------------
def _table_row(r: Row) -> str:
    if "solve_s" not in r:
        return f"{r['method']:<9s} {r['grid_label'][:30]:<30s} {r['grid']['N']:>5d}  {r['status']}"
    g = r["grid"]
    glab = "textbook (Opti/MX/inv M)" if r["method"] == "textbook" else ("benchmark (elements=1)" if g["elements"] == 1 else f"default (el={g['elements']}, gr={g['grading']:g})")
    if r.get("jit"):
        glab += " + jit"
    hess = r["t_wall_nlp"].get("t_wall_nlp_hess_l", math.nan) / max(1, r["iterations"]) * MS_PER_S
    status = r["status"] + (" (max_iter cap)" if r.get("max_iter_reached") else "")
    return (
        f"{r['method']:<9s} {glab:<30s} {g['N']:>5d} {r.get('n_variables', -1):>7d} {fmt(r['build_s'], '8.3f')} {fmt(r['solve_s'], '8.3f')} {r['iterations']:>5d} "
        f"{fmt(r['s_per_iter'] * MS_PER_S, '8.2f')} {fmt(r['nlp_eval_share'], '5.2f')} {fmt(hess, '10.2f')} {fmt(r['objective'], '15.10f')} {fmt(r['resim_error_ell'], '11.2e')} "
        f"{fmt(r.get('call_cpu_s', r.get('solve_cpu_s')), '8.3f')}  {status}"
    )


def _solves(data: Row) -> list[str]:
    """The scaling and side-by-side tables."""
    meta = data["meta"]
    L = [f"Benchmark ({'quick' if meta['quick'] else 'full'}), {meta['date']}, casadi {meta['casadi']}, {meta['cpu_count']} CPUs, load average at start {meta['loadavg_start']}", ""]
    head = f"{'method':<9s} {'grid':<30s} {'N':>5s} {'n_w':>7s} {'build s':>8s} {'solve s':>8s} {'it':>5s} {'ms/it':>8s} {'eval':>5s} {'hess ms/it':>10s} {'objective':>15s} {'resim err ℓ':>11s} {'CPU s':>8s}  status"
    for title, rows in (
        ("Scaling in N: product from rest on the benchmark problem (one run each)", data["scaling"]),
        (f"Side by side at the textbook N (best of {meta['config']['repeats']} interleaved runs by wall time per iteration)", data["side_by_side"] + data["textbook"]),
    ):
        L.append(title + ". ms/it = Ipopt wall time / iterations; eval = its share in NLP callbacks")
        L.append(head)
        L.extend(_table_row(r) for r in rows)
        L.append("")
    L.append("CPU s: product = process CPU of the whole solve() call (build, solve, re-simulation); textbook = Ipopt's t_proc_total")
    L.append("")
    return L


def _comparison(data: Row) -> list[str]:
    """Product against textbook: objectives and time ratios."""
    L = ["Product vs textbook (ratio = product/textbook; speedup = textbook/product)"]
    L.append(
        f"{'N':>5s} {'product grid':<48s} {'J product':>15s} {'J textbook':>15s} {'rel diff':>9s} {'ratio t/it':>10s} {'ratio solve':>11s} {'speedup/it':>10s}"
        f" {'CPU ratio t/it':>14s} {'CPU ratio solve':>15s} {'CPU speedup/it':>14s}"
    )
    for c in data["comparison"]:
        L.append(
            f"{c['N']:>5d} {c['product_grid']:<48s} {fmt(c['product_objective'], '15.10f')} {fmt(c['textbook_objective'], '15.10f')} {fmt(c['objective_rel_diff'], '9.1e')} "
            f"{fmt(c['ratio_time_per_iter'], '10.3f')} {fmt(c['ratio_solve_time'], '11.3f')} {fmt(c['speedup_per_iter'], '10.2f')}"
            f" {fmt(c.get('cpu_ratio_time_per_iter'), '14.3f')} {fmt(c.get('cpu_ratio_solve_time'), '15.3f')} {fmt(c.get('cpu_speedup_per_iter'), '14.2f')}"
        )
        if "textbook_from_product_optimum" in c:
            x = c["textbook_from_product_optimum"]
            L.append(f"      not the same local optimum (|ΔJ|/J > {SAME_OPTIMUM_RTOL:g}); textbook started at the product's optimum: J = {fmt(x.get('objective'), '.10f')} after {x.get('iterations')} it (rel. diff to product {fmt(x.get('rel_diff_to_product'), '.1e')})")
    L.append("")
    return L


def _warm_starts(data: Row) -> list[str]:
    """The warm-start table."""
    L = ["Warm starts (product; total = build + initial guess + solve)"]
    L.append(f"{'case':<42s} {'grid':<9s} {'init':<9s} {'it':>5s} {'(+coarse)':>9s} {'solve s':>8s} {'init s':>7s} {'total s':>8s} {'objective':>15s} {'resim err ℓ':>11s}  status")
    for r in data["warm_starts"]:
        if "solve_s" not in r:
            L.append(f"{r['case']:<42s} {r['init']:<9s} {r['status']}")
            continue
        g = "el=1" if r["grid"]["elements"] == 1 else f"el={r['grid']['elements']}"
        extra = f"+{r['init_iterations']}" if "init_iterations" in r else ""
        note = ""
        if "init_explicit_status" in r:
            note = f" (explicit: {r['init_explicit_status']} at {r['init_explicit_t_end_s'] / BENCHMARK.params.scales.time_s:.1f} τ)"
        L.append(
            f"{r['case'][:42]:<42s} {g + ' N=' + str(r['grid']['N']):<9s} {r['init']:<9s} {r['iterations']:>5d} {extra:>9s} {fmt(r['solve_s'], '8.3f')} {fmt(r['init_s'], '7.3f')} "
            f"{fmt(r['total_s'], '8.3f')} {fmt(r['objective'], '15.10f')} {fmt(r['resim_error_ell'], '11.2e')}  {r['status']}{note}"
        )
    L.append("")
    return L


def _explicit(data: Row) -> list[str]:
    """The explicit method per scenario."""
    L = ["Explicit method per scenario (integration = the integrator loop; the rest of the call builds its Functions and samples the output)"]
    L.append(f"{'scenario':<16s} {'status':<11s} {'t_stop τ':>9s} {'model ms':>9s} {'other ms':>9s} {'integ. ms':>10s} {'n_rhs':>6s} {'μs/rhs':>7s} {'call CPU ms':>11s}")
    for e in data["explicit"]:
        L.append(
            f"{e['scenario']:<16s} {e['status']:<11s} {e['t_stop_tau']:>9.2f} {e['model_build_s'] * MS_PER_S:>9.1f} {e['functions_and_output_s'] * MS_PER_S:>9.1f} "
            f"{e['integration_s'] * MS_PER_S:>10.1f} {e['n_rhs']:>6d} {e['us_per_rhs']:>7.1f} {e['call_cpu_s'] * MS_PER_S:>11.1f}"
        )
    return L


def _profile(data: Row) -> list[str]:
    """Per callback of the profile N: calls, wall and CPU ms per call."""
    prof = data.get("profile", {})
    if not prof:
        return []
    L = ["", f"Profile at N={prof['N']} (benchmark grid), per callback: calls, wall ms/call, CPU ms/call"]
    for key in ("product", "product_jit", "textbook"):
        p = prof.get(key)
        if not p or "error" in p:
            if p:
                L.append(f"  {key}: {p['error']}")
            continue
        cbs = ", ".join(
            f"{n} {c['calls']}×{c['ms_per_call_wall']:.2f}" + (f"/{c['ms_per_call_cpu']:.2f}" if "ms_per_call_cpu" in c else "") for n, c in p["callbacks"].items()
        )
        extra = ""
        if "ipopt_internal_cpu_s" in p:
            extra = f"; Ipopt internal (KKT etc.) {p['ipopt_internal_ms_per_iter_cpu']:.2f} ms/it CPU; transcribe {p['transcribe_s']:.2f} s, nlpsol {p['nlpsol_s']:.2f} s"
        L.append(f"  {key:<12s} it={p['iterations']}, {p['ms_per_iter_wall']:.2f} ms/it wall, {p['ms_per_iter_cpu']:.2f} ms/it CPU{extra}")
        L.append(f"               {cbs}")
        if "element_instructions" in p:
            L.append(f"               element Function instructions {p['element_instructions']} × {p['n_elements']} elements")
    return L


def _growth_lines(sp: list[Row]) -> list[str]:
    """The per-iteration growth from the smallest to the largest N, per Ipopt option set."""
    by = {(bool(p.get("extra_ipopt")), p["grid"]["N"]): p for p in sp}
    ns = sorted({p["grid"]["N"] for p in sp})
    if len(ns) < 2:
        return []
    lo, hi = ns[0], ns[-1]
    L = []
    for what_if in (False, True):
        if (what_if, lo) in by and (what_if, hi) in by:
            a, b = by[(what_if, lo)], by[(what_if, hi)]
            L.append(
                f"  N={hi}/N={lo} per iteration ({'what-if options' if what_if else 'product options'}): total {ratio(b['ms_per_iter_cpu'], a['ms_per_iter_cpu']):.1f}x, "
                f"evaluations {ratio(b.get('function_evaluations_ms_per_iter_cpu', math.nan), a.get('function_evaluations_ms_per_iter_cpu', math.nan)):.1f}x, "
                f"linear algebra {ratio(b.get('linear_algebra_ms_per_iter_cpu', math.nan), a.get('linear_algebra_ms_per_iter_cpu', math.nan)):.1f}x"
            )
    return L


def _scaling_profile(data: Row) -> list[str]:
    """CPU per iteration over the first iterations, split by Ipopt's timing table."""
    sp = [p for p in data.get("scaling_profile", []) if "ms_per_iter_cpu" in p]
    if not sp:
        return []
    L = ["", f"Per-iteration CPU over the first {data['meta']['config']['scaling_profile_iters']} iterations (product NLP, benchmark grid; Ipopt's timing table)"]
    L.append(f"{'Ipopt options':<26s} {'N':>5s} {'it':>4s} {'ms/it CPU':>10s} {'evaluations':>12s} {'hess_l ms':>10s} {'jac_g ms':>9s} {'lin. algebra':>13s} {'regularised it':>15s}")
    for p in sp:
        it = max(1, p["iterations"])
        cb = p["callbacks"]
        opt = ", ".join(f"{k}={v}" for k, v in p.get("extra_ipopt", {}).items()) or "product's"
        L.append(
            f"{opt:<26s} {p['grid']['N']:>5d} {p['iterations']:>4d} {p['ms_per_iter_cpu']:>10.2f} {fmt(p.get('function_evaluations_ms_per_iter_cpu'), '12.2f')} "
            f"{cb.get('hess_l', {}).get('cpu_s', math.nan) / it * MS_PER_S:>10.2f} {cb.get('jac_g', {}).get('cpu_s', math.nan) / it * MS_PER_S:>9.2f} "
            f"{fmt(p.get('linear_algebra_ms_per_iter_cpu'), '13.2f')} {p['regularised_iterations']:>15d}"
        )
    return L + _growth_lines(sp)


def format_tables(data: Row, speed_lines: Sequence[str] | None = None) -> str:
    """The human-readable tables of one run of the solver section, then ``speed_lines`` (the
    speed part's tables, :func:`benchmarks.speed.format_lines`), the targets last."""
    L = _solves(data) + _comparison(data) + _warm_starts(data) + _explicit(data) + _profile(data) + _scaling_profile(data)
    L.append("")
    if speed_lines is not None:
        L.append("")
        L.extend(speed_lines)
    L.append("")
    L.append("Targets (measured now; before = the old behaviour measured in the same run)")
    L.extend(target_lines(data["targets"]))
    return "\n".join(L) + "\n"


__all__ = ["check_targets", "format_tables", "target", "target_lines"]
