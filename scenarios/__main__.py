"""Command line: ``python -m scenarios {list,solve,compare,controllability,readme,regression,sweep}``.

Exit status: 0 success; 1 a solver failed (Ipopt's status on one line); 2 bad input (the bad
value named); 130 interrupted (what was computed is saved, marked "interrupted").
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path as FsPath
from typing import Any

EXIT_OK = 0
EXIT_SOLVER_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
DEFAULT_OUT = FsPath("results")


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


def _check_out(out: FsPath) -> None:
    """ValueError unless results can be written under ``out`` (checked before any work)."""
    probe = FsPath(out)
    if probe.exists() and not probe.is_dir():
        raise ValueError(f"--out {str(out)!r} exists and is not a folder")
    while not probe.exists():  # the nearest existing ancestor must be a writable folder
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise ValueError(f"--out {str(out)!r}: cannot write under {str(probe)!r}")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m scenarios", description="Solve, compare and inspect the swimmer's scenarios.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sub.add_parser("list", help="list the scenarios", description="List the built-in scenarios.")

    s = sub.add_parser(
        "solve",
        help="explicit method, then optimal control; save results",
        description="Run the explicit method, then the optimal control warm-started as asked, save results/NAME/.",
    )
    s.add_argument("name", help="scenario name, 'all', or a path to a scenario .toml file")
    s.add_argument("--out", type=FsPath, default=DEFAULT_OUT, help="results folder (default: results)")
    s.add_argument("--N", type=_positive_int, help="control intervals")
    s.add_argument("--degree", type=_positive_int, help="collocation degree")
    s.add_argument("--scheme", choices=["radau", "legendre"], help="collocation scheme")
    s.add_argument("--elements", type=_positive_int, help="collocation elements per control interval")
    s.add_argument("--mode", choices=["exact", "tube", "penalty", "point"], help="tracking mode")
    s.add_argument("--eps", type=_float, dest="eps_um", help="tube radius (um)")
    s.add_argument("--weight", type=_float, help="penalty weight w (nondimensional)")
    s.add_argument("--delta", type=_float, help="lower bound on D (units D0)")
    s.add_argument("--hmax", type=_float, dest="hmax_mT", help="bound on |H| (mT)")
    s.add_argument("--init", choices=["explicit", "rest", "cascade"], help="initial guess")
    s.add_argument("--max-iter", type=_positive_int, dest="max_iter", help="Ipopt iteration limit")
    s.add_argument("--no-gif", action="store_true", help="skip the animated GIF")
    s.add_argument("--quiet", action="store_true", help="no progress output")

    c = sub.add_parser(
        "compare",
        help="exact tracking vs optimal control modes, Pareto sweep",
        description="Exact tracking against the optimal control in its modes, and energy against tube radius.",
    )
    c.add_argument("name", help="scenario name or .toml path")
    c.add_argument("--out", type=FsPath, default=DEFAULT_OUT, help="results folder (default: results)")
    c.add_argument("--quiet", action="store_true", help="no progress output")

    k = sub.add_parser(
        "controllability",
        help="linearised controllability and minimum-energy steering",
        description="Kalman test, minimum-energy steering (cvxpy) and its check on the nonlinear model.",
    )
    k.add_argument("--out", type=FsPath, default=DEFAULT_OUT, help="results folder (default: results)")
    k.add_argument("--quiet", action="store_true", help="no progress output")

    r = sub.add_parser("readme", help="write results/README.md from the saved summaries",
                       description="Regenerate the results table from OUT/*/summary.json.")
    r.add_argument("--out", type=FsPath, default=DEFAULT_OUT, help="results folder (default: results)")

    g = sub.add_parser("regression", help="recompute the regression values",
                       description="Recompute Ipopt objectives per scenario and mode; --update writes tests/regression/.")
    g.add_argument("--update", action="store_true", help="write tests/regression/NAME.json")
    g.add_argument("names", nargs="*", help="scenarios (default: all)")

    w = sub.add_parser("sweep", help="a design or parameter sweep on Dask (see scenarios/sweep.py)",
                       description="Run the cells of a sweep file without a row yet; OUT/sweeps/NAME/.")
    w.add_argument("spec", help="a sweep .toml file, or the name of a built-in one")
    w.add_argument("--out", type=FsPath, default=DEFAULT_OUT, help="results folder (default: results)")
    w.add_argument("--workers", type=_positive_int, help="worker processes of the local cluster (default: one per core)")
    w.add_argument("--scheduler", metavar="ADDRESS", help="use the Dask cluster at ADDRESS (e.g. tcp://host:8786)")
    w.add_argument("--serial", action="store_true", help="run the cells in this process, one after the other")
    w.add_argument("--retry-failed", action="store_true", help="also run the cells recorded as failed")
    w.add_argument("--dry-run", action="store_true", help="validate and list the cells to run; run nothing")
    w.add_argument("--quiet", action="store_true", help="no progress output")
    return p


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    keys = ("N", "degree", "scheme", "elements", "mode", "eps_um", "weight", "delta", "hmax_mT", "init", "max_iter")
    return {k: getattr(args, k) for k in keys}


def _cmd_list() -> int:
    from scenarios.registry import registry

    for name, sc in registry().items():
        T_tau = sc.T_s / sc.params.scales.time_s
        print(f"{name:18s} {type(sc.path).__name__:12s} T = {sc.T_s:.4g} s ({T_tau:.0f} tau)  "
              f"ocp: {sc.ocp.problem.get('mode', 'penalty')}, N = {sc.ocp.grid.N}   {sc.description}")
    return EXIT_OK


def _cmd_solve(args: argparse.Namespace) -> int:
    from scenarios.registry import get, registry
    from scenarios.runner import solve_scenario

    scenarios = list(registry().values()) if args.name == "all" else [get(args.name)]
    _check_out(args.out)
    planned: list[tuple[Any, Any]] = []
    for sc in scenarios:  # bad combinations fail here, before any work
        try:
            settings = sc.ocp.with_overrides(**_overrides(args))
            sc.problem(settings)
        except ValueError as err:
            raise ValueError(f"[{sc.name}] {err}") from None
        planned.append((sc, settings))
    status = EXIT_OK
    for sc, settings in planned:
        res = solve_scenario(sc, args.out, settings, progress=not args.quiet, gif=not args.no_gif,
                             log=(lambda *a: None) if args.quiet else print)
        print(f"[{sc.name}] results in {res.out_dir}/")
        if res.interrupted:
            print(f"[{sc.name}] interrupted: partial results saved with status 'interrupted'", file=sys.stderr)
            return EXIT_INTERRUPTED
        if not res.ocp_ok:
            st = res.ocp.status if res.ocp is not None else "not run"
            hint = res.ocp.stats.get("hint", "") if res.ocp is not None else ""
            print(f"[{sc.name}] optimal control failed: Ipopt status {st}{'; ' + hint if hint else ''}", file=sys.stderr)
            status = EXIT_SOLVER_FAILED
    return status


def _cmd_compare(args: argparse.Namespace) -> int:
    from scenarios.registry import get
    from scenarios.runner import SUCCESS_STATUSES, compare_scenario

    sc = get(args.name)
    _check_out(args.out)
    table = compare_scenario(sc, args.out, progress=not args.quiet)
    print(f"[{sc.name}] comparison in {args.out / sc.name / 'compare'}/")
    if table.get("interrupted"):
        print(f"[{sc.name}] interrupted: the rows computed so far are saved with status 'interrupted'", file=sys.stderr)
        return EXIT_INTERRUPTED
    failed = [k for k, r in table["rows"].items() if k != "explicit" and r["status"] not in SUCCESS_STATUSES]
    if failed:
        print(f"[{sc.name}] not solved: {', '.join(failed)}", file=sys.stderr)
        return EXIT_SOLVER_FAILED
    return EXIT_OK


def _cmd_controllability(args: argparse.Namespace) -> int:
    from scenarios.controllability import run

    _check_out(args.out)
    out = args.out / "controllability"
    run(out, progress=not args.quiet)
    print(f"controllability results in {out}/")
    return EXIT_OK


def _cmd_readme(args: argparse.Namespace) -> int:
    from scenarios.report import write_results_readme

    path = write_results_readme(args.out)
    print(f"wrote {path}")
    return EXIT_OK


def _cmd_regression(args: argparse.Namespace) -> int:
    from scenarios.regression import run_regression

    return run_regression(args.names or None, update=args.update)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from scenarios.sweep import command

    _check_out(args.out)
    return command(args)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        handler = {
            "list": lambda: _cmd_list(),
            "solve": lambda: _cmd_solve(args),
            "compare": lambda: _cmd_compare(args),
            "controllability": lambda: _cmd_controllability(args),
            "readme": lambda: _cmd_readme(args),
            "regression": lambda: _cmd_regression(args),
            "sweep": lambda: _cmd_sweep(args),
        }[args.command]
        return handler()
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except ValueError as err:  # bad input anywhere at the boundary: one line
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
