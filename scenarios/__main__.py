"""Command line: ``python -m scenarios {list,solve,compare,controllability,readme,gaits,execute,sweep,regression,replay}``.

Exit status: 0 success (every optimal control verified); 1 a solver failed (Ipopt's status
on one line); 2 bad input (the bad value named); 3 a plan was solved but not verified (its
fields, re-simulated, leave the plan, the tube or the target: which check and what to try
on one line); 130 interrupted by Ctrl-C or SIGTERM (what was computed is saved, marked
"interrupted").
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path as FsPath
from typing import Any

from scenarios.exit_codes import EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_OK, EXIT_SOLVER_FAILED, EXIT_UNVERIFIED, worst

DEFAULT_OUT: FsPath = FsPath("results")
"""Where results go unless --out says otherwise."""
OVERRIDE_KEYS: tuple[str, ...] = (
    "N", "degree", "scheme", "elements", "mode", "eps_um", "weight", "delta", "hmax_mT", "init", "max_iter",
    "max_wall_time_s", "budget_s", "resim_tol_um", "refine", "solver",
)
"""Options of ``solve`` that override a scenario's optimal-control settings."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit status 2
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _nearest_existing(path: FsPath) -> FsPath:
    probe = FsPath(path)
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    return probe


def _check_out(out: FsPath) -> None:
    """ValueError unless results can be written under ``out`` (checked before any work, by
    creating and removing a hidden folder in its nearest existing ancestor: permissions
    alone do not tell, e.g. under /proc or /sys, or on a read-only file system)."""
    probe = FsPath(out)
    if probe.exists() and not probe.is_dir():
        raise ValueError(f"--out {str(out)!r} exists and is not a folder")
    base = _nearest_existing(probe)
    if not base.is_dir():
        raise ValueError(f"--out {str(out)!r}: {str(base)!r} is not a folder")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".write-probe.", dir=base))
    except OSError as err:
        raise ValueError(f"--out {str(out)!r}: cannot write under {str(base)!r} ({err.strerror or err})") from None


def _add_solve(sub: Any, common: list[argparse.ArgumentParser]) -> None:
    """The ``solve`` command: a scenario (or all), with optimal-control overrides."""
    from ocp.grid import SCHEMES
    from ocp.problem import MODES
    from ocp.solver import INIT_AUTO, INIT_KINDS, SOLVERS

    s = sub.add_parser(
        "solve",
        parents=common,
        help="explicit method, then optimal control; judge and save results",
        description="Run the explicit method, then the optimal control warm-started as asked, judge both by "
        "re-simulation, save results/NAME/.",
    )
    s.add_argument("name", help="scenario name, 'all', or a path to a scenario .toml file")
    s.add_argument("--N", type=_positive_int, help="control intervals")
    s.add_argument("--degree", type=_positive_int, help="collocation degree")
    s.add_argument("--scheme", choices=SCHEMES, help="collocation scheme")
    s.add_argument("--elements", type=_positive_int, help="collocation elements per control interval")
    s.add_argument("--mode", choices=MODES, help="tracking mode")
    s.add_argument("--eps", type=_float, dest="eps_um", help="tube radius (um)")
    s.add_argument("--weight", type=_float, help="penalty weight w (nondimensional)")
    s.add_argument("--delta", type=_float, help="lower bound on D (units D0)")
    s.add_argument("--hmax", type=_float, dest="hmax_mT", help="bound on |H| (mT)")
    s.add_argument("--init", choices=(*INIT_KINDS, INIT_AUTO), help="initial guess (a failed start falls back to the others; default: the scenario's, "
                        "'auto' = cascade from 400 control intervals on, else explicit)")
    s.add_argument("--max-iter", type=_positive_int, dest="max_iter", help="Ipopt iteration limit")
    s.add_argument("--max-wall-time", type=_float, dest="max_wall_time_s", help="wall-time limit of one Ipopt run (s)")
    s.add_argument("--budget", type=_float, dest="budget_s",
                   help="wall budget of the whole optimal control (s): every start, cascade level and refinement round "
                        "together; when it runs out the best iterate is saved with a diagnosis (default 900)")
    s.add_argument("--resim-tol", type=_float, dest="resim_tol_um",
                   help="verdict tolerance (um): how far the re-simulation may leave the plan (default 1e-3 l)")
    s.add_argument("--refine", action=argparse.BooleanOptionalAction, default=None,
                   help="mesh refinement by re-simulation from the grid until the plan re-simulates within the "
                        "verdict tolerance (--resim-tol); default on, --no-refine solves on the grid as given")
    s.add_argument("--solver", choices=SOLVERS, help="NLP solver (default ipopt)")
    s.add_argument("--no-gif", action="store_true", help="skip the animated GIF")
    s.add_argument("--eps-study", action="store_true", help="long-range scenarios: also the smallest eps the planner holds")


def _add_studies(sub: Any, common: list[argparse.ArgumentParser], out: argparse.ArgumentParser) -> None:
    """``compare``, ``controllability`` and ``readme``."""
    c = sub.add_parser(
        "compare",
        parents=common,
        help="exact tracking vs optimal control modes, Pareto sweep",
        description="Exact tracking against the optimal control in its modes, and energy against tube radius.",
    )
    c.add_argument("name", help="scenario name or .toml path")
    sub.add_parser(
        "controllability",
        parents=common,
        help="linearised controllability and minimum-energy steering",
        description="Kalman test, minimum-energy steering (cvxpy) and its check on the nonlinear model.",
    )
    sub.add_parser("readme", parents=[out], help="write results/README.md from the saved summaries",
                   description="Regenerate the results table from OUT/*/summary.json.")


def _add_gaits(sub: Any, common: list[argparse.ArgumentParser]) -> None:
    """The ``gaits`` command: a gait library per bound."""
    gp = sub.add_parser("gaits", parents=common, help="optimal periodic gaits: build a gait library",
                        description="Solve, verify and save a gait library (results/gaits/NAME_<Hmax>mT/).")
    gp.add_argument("spec", nargs="?", default="table", help="gait specification name or .toml path (default: table)")
    gp.add_argument("--hmax", type=_float, nargs="+", dest="hmax_mT", help="bound(s) on |H| (mT); one library each")
    gp.add_argument("--alpha0", type=_float, dest="alpha0_rad", help="rest angle of the last joint (rad)")
    gp.add_argument("--speed-curve", action="store_true", help="also the fastest gait and sinusoid against Hmax")
    gp.add_argument("--no-gif", action="store_true", help="skip the animated GIF")


def _add_execute(sub: Any, common: list[argparse.ArgumentParser]) -> None:
    """The ``execute`` command: the execution study."""
    x = sub.add_parser(
        "execute",
        parents=common,
        help="execute plans on perturbed, noisy swimmers: open loop, TVLQR, MPC (Monte Carlo)",
        description="Plan each scenario, then execute the plan on drawn true swimmers; writes OUT/execution/NAME/.",
    )
    x.add_argument("names", nargs="*", help="scenarios (default: circle, rescue_line, circle_alpha0_0.1)")
    x.add_argument("--draws", type=_positive_int, help="draws per scenario and method (default 100)")
    x.add_argument("--methods", help="comma-separated: open_loop,open_loop_body,tvlqr,mpc (default all)")
    x.add_argument("--workers", type=_positive_int, help="worker processes (default 2)")
    x.add_argument("--mismatch", type=_float, help="parameter error half-width X (%%, default 10)")
    x.add_argument("--per-interval", type=_positive_int, dest="per_interval", help="measurements per control interval (default 4)")
    x.add_argument("--first-seed", type=int, dest="first_seed", help="first seed (default 0)")
    x.add_argument("--keep", action="store_true",
                   help="keep the previous run's methods not named by --methods (same settings and plan required)")


def _add_regression_and_sweep(sub: Any) -> None:
    """``regression`` and ``sweep`` (their own --out and --quiet)."""
    g = sub.add_parser("regression", help="recompute the regression values",
                       description="Recompute Ipopt objectives per scenario and mode; --update writes tests/regression/.")
    g.add_argument("--update", action="store_true", help="write tests/regression/NAME.json")
    g.add_argument("names", nargs="*", help="scenarios (default: all)")
    w = sub.add_parser("sweep", help="a design or parameter sweep on Dask (see scenarios/sweep/)",
                       description="Run the cells of a sweep file without a row yet; OUT/sweeps/NAME/.")
    w.add_argument("spec", help="a sweep .toml file, or the name of a built-in one")
    w.add_argument("--out", type=FsPath, default=DEFAULT_OUT, help="results folder (default: results)")
    w.add_argument("--workers", type=_positive_int, help="worker processes of the local cluster (default: one per core)")
    w.add_argument("--scheduler", metavar="ADDRESS", help="use the Dask cluster at ADDRESS (e.g. tcp://host:8786)")
    w.add_argument("--serial", action="store_true", help="run the cells in this process, one after the other")
    w.add_argument("--retry-failed", action="store_true", help="also run the cells recorded as failed")
    w.add_argument("--dry-run", action="store_true", help="validate and list the cells to run; run nothing")
    w.add_argument("--quiet", action="store_true", help="no progress output")


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser: one sub-parser per command, errors on one line (exit 2)."""
    out = _Parser(add_help=False)
    out.add_argument("--out", type=FsPath, default=DEFAULT_OUT, help="results folder (default: results)")
    quiet = _Parser(add_help=False)
    quiet.add_argument("--quiet", action="store_true", help="no progress output")
    common = [out, quiet]
    p = _Parser(prog="python -m scenarios", description="Solve, compare and inspect the swimmer's scenarios.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sub.add_parser("list", help="list the scenarios", description="List the built-in scenarios.")
    _add_solve(sub, common)
    _add_studies(sub, common, out)
    _add_gaits(sub, common)
    _add_execute(sub, common)
    _add_regression_and_sweep(sub)
    _add_replay(sub)
    return p


def _add_replay(sub: Any) -> None:
    r = sub.add_parser("replay", help="re-simulate a saved trajectory CSV and report its largest deviation",
                       description="Re-simulate any trajectory CSV the product writes (ocp, explicit, resim, longrange, gait, "
                                   "plan) from its first row with its own field, as its first line says the field is held; "
                                   "exit 0 within the tolerance, 3 beyond.")
    r.add_argument("csv", type=FsPath, help="the trajectory CSV")
    r.add_argument("--params", type=FsPath, help="a JSON file with the swimmer's params block (default: the CSV's "
                                                 "own .json, or summary.json / library.json beside it)")
    r.add_argument("--tol", type=_float, dest="tol_um", help="tolerance (um; default 1e-3 body lengths)")


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {k: getattr(args, k) for k in OVERRIDE_KEYS}


def _cmd_list() -> int:
    from scenarios.registry import registry

    for name, sc in registry().items():
        T_tau = sc.T_s / sc.params.scales.time_s
        print(f"{name:18s} {type(sc.path).__name__:12s} T = {sc.T_s:.4g} s ({T_tau:.0f} tau)  "
              f"ocp: {sc.ocp.problem.get('mode', 'penalty')}, N = {sc.ocp.grid.N}   {sc.description}")
    from scenarios import longrange as longrange_run

    for line in longrange_run.list_lines():
        print(line)
    return EXIT_OK


def _report(name: str, res: Any) -> int:
    """One line on standard error for a run that is not verified; its exit status."""
    oc = res.ocp
    if res.status == "verified":
        return EXIT_OK
    if res.status == "ocp_failed":
        st = oc.status if oc is not None else "not run"
        hint = oc.stats.get("hint", "") if oc is not None else ""
        print(f"[{name}] optimal control failed: Ipopt status {st}{'; ' + hint if hint else ''}", file=sys.stderr)
        return EXIT_SOLVER_FAILED
    hint = oc.stats.get("verdict_hint", "")
    print(f"[{name}] {oc.verdict}{'; try: ' + hint if hint else ''}", file=sys.stderr)
    return EXIT_UNVERIFIED


def _cmd_solve(args: argparse.Namespace) -> int:
    from scenarios.registry import get, registry
    from scenarios.runner import solve_scenario

    from scenarios import longrange as longrange_run

    if args.name != "all" and longrange_run.is_longrange(args.name):  # the two-scale planner
        _check_out(args.out)
        return longrange_run.cmd_solve(args)
    scenarios = list(registry().values()) if args.name == "all" else [get(args.name)]
    planned: list[tuple[Any, Any]] = []
    for sc in scenarios:  # bad combinations fail here, before any work
        try:
            settings = sc.ocp.with_overrides(**_overrides(args))
            sc.problem(settings)
        except ValueError as err:
            raise ValueError(f"[{sc.name}] {err}") from None
        planned.append((sc, settings))
    _check_out(args.out)
    codes = []
    for sc, settings in planned:
        res = solve_scenario(sc, args.out, settings, progress=not args.quiet, gif=not args.no_gif,
                             log=(lambda *a: None) if args.quiet else print)
        print(f"[{sc.name}] results in {res.out_dir}/ ({res.status})")
        if res.interrupted:
            print(f"[{sc.name}] interrupted: partial results saved with status 'interrupted'", file=sys.stderr)
            return EXIT_INTERRUPTED
        codes.append(_report(sc.name, res))
    return worst(codes)


def _cmd_compare(args: argparse.Namespace) -> int:
    from scenarios.registry import get
    from scenarios.runner import compare_scenario

    from scenarios import longrange as longrange_run

    if longrange_run.is_longrange(args.name):  # exact tracking, full-horizon collocation, two-scale planner
        _check_out(args.out)
        return longrange_run.cmd_compare(args)
    sc = get(args.name)
    _check_out(args.out)
    table = compare_scenario(sc, args.out, progress=not args.quiet, log=(lambda *a: None) if args.quiet else print)
    print(f"[{sc.name}] comparison in {args.out / sc.name / 'compare'}/")
    if table.get("interrupted"):
        print(f"[{sc.name}] interrupted: the rows computed so far are saved with status 'interrupted'", file=sys.stderr)
        return EXIT_INTERRUPTED
    rows = {k: r for k, r in table["rows"].items() if k != "explicit"}
    failed = [k for k, r in rows.items() if not r["success"]]
    unverified = [k for k, r in rows.items() if r["success"] and not r["verified"]]
    if failed:
        print(f"[{sc.name}] not solved: {', '.join(failed)}", file=sys.stderr)
        return EXIT_SOLVER_FAILED
    if unverified:
        print(f"[{sc.name}] solved but not verified by re-simulation: {', '.join(unverified)}", file=sys.stderr)
        return EXIT_UNVERIFIED
    return EXIT_OK


def _cmd_controllability(args: argparse.Namespace) -> int:
    from scenarios.controllability import OUT_NAME, run
    from scenarios.staging import INTERRUPTED

    _check_out(args.out)
    out = args.out / OUT_NAME
    summary = run(out, progress=not args.quiet)
    print(f"controllability results in {out}/")
    if summary.get("status") == INTERRUPTED:
        print(f"interrupted during {summary.get('interrupted_during')}: what was computed is saved", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK


def _cmd_readme(args: argparse.Namespace) -> int:
    from scenarios.report import write_results_readme

    path = write_results_readme(args.out)
    print(f"wrote {path}")
    return EXIT_OK


def _cmd_gaits(args: argparse.Namespace) -> int:
    from scenarios.gaits import cmd_gaits

    _check_out(args.out)
    return cmd_gaits(args)


def _cmd_execute(args: argparse.Namespace) -> int:
    from scenarios.execute import cli

    _check_out(args.out)
    return cli(args)


def _cmd_regression(args: argparse.Namespace) -> int:
    from scenarios.regression import run_regression

    return run_regression(args.names or None, update=args.update)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from scenarios.sweep import command

    _check_out(args.out)
    return command(args)


def _cmd_replay(args: argparse.Namespace) -> int:
    from ocp.replay import replay_csv

    rep = replay_csv(args.csv, args.params, args.tol_um)
    print(rep.line())
    return EXIT_OK if rep.within else EXIT_UNVERIFIED


def _use_file_backend() -> None:
    """Figures go to files: matplotlib's Agg backend unless MPLBACKEND says otherwise."""
    if not os.environ.get("MPLBACKEND"):
        import matplotlib

        matplotlib.use("Agg")


def main(argv: list[str] | None = None) -> int:
    """Run one command; its exit status (scenarios.exit_codes).

    The whole command runs inside the stop guard (:mod:`ocp.interrupts`): Ctrl-C and SIGTERM
    set a flag the computation checks between CasADi calls; the command saves what it has and
    exits 130 (also when the stop came too late to interrupt anything).
    """
    from ocp.interrupts import stop_on_signals

    args = build_parser().parse_args(argv)
    _use_file_backend()
    handler = {
        "list": lambda: _cmd_list(),
        "solve": lambda: _cmd_solve(args),
        "compare": lambda: _cmd_compare(args),
        "controllability": lambda: _cmd_controllability(args),
        "readme": lambda: _cmd_readme(args),
        "gaits": lambda: _cmd_gaits(args),
        "execute": lambda: _cmd_execute(args),
        "regression": lambda: _cmd_regression(args),
        "sweep": lambda: _cmd_sweep(args),
        "replay": lambda: _cmd_replay(args),
    }[args.command]
    try:
        with stop_on_signals() as stop:
            code = handler()
        if stop and code != EXIT_INTERRUPTED:  # a stop that came too late to interrupt anything
            print("interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        return code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ValueError as err:  # bad input anywhere at the boundary: one line
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
