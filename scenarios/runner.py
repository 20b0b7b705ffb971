"""Solve scenarios, compare methods, save results (atomically, whole folders).

``solve_scenario`` runs the explicit method, then the optimal control warm-started as asked,
and writes ``OUT/NAME/``: ``summary.json``, ``explicit.csv``/``.json``, ``ocp.csv``/``.json``,
the figures and an animated GIF. The folder is assembled next to its destination and swapped
in at the end, so a re-run replaces a scenario's results whole and an interrupted one leaves
the previous results untouched (or, on Ctrl-C, the partial results marked "interrupted").
"""

from __future__ import annotations

import contextlib
import glob
import os
import shutil
import signal
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from types import FrameType
from typing import Any

import casadi as ca
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ocp import plots  # noqa: E402
from ocp.solution import Solution, atomic_write_text, to_json  # noqa: E402
from ocp.solver import INTERRUPTED_STATUS, solve  # noqa: E402
from scenarios.progress import progress as progress_bar  # noqa: E402
from scenarios.registry import OcpSettings, Scenario  # noqa: E402

SUCCESS_STATUSES: frozenset[str] = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level"})
"""Ipopt return statuses counted as a solved optimal control."""
FIGURE_DPI: int = 110
"""Resolution of the PNG figures."""


def ipopt_version() -> str:
    """Ipopt's version, read from the library CasADi ships."""
    libdir = os.path.dirname(ca.__file__)
    found = sorted(glob.glob(os.path.join(libdir, "libipopt.so.*.*.*")) + glob.glob(os.path.join(libdir, "libipopt.*.dylib")))
    for f in found:
        tail = os.path.basename(f).split("libipopt.so.")[-1]
        if tail.count(".") == 2:
            return tail
    return "unknown"


def versions() -> dict[str, str]:
    """Versions of the solvers behind a result."""
    return {"casadi": ca.__version__, "ipopt": ipopt_version()}


def method_summary(sol: Solution) -> dict[str, Any]:
    """The per-method entry of summary.json."""
    s = sol.summary()
    return {
        "status": sol.status,
        "success": bool(sol.success),
        "energy_mT2_s": s.get("energy_mT2_s"),
        "max_field_mT": s.get("max_field_mT"),
        "max_tracking_error_um": s.get("max_tracking_error_um"),
        "min_D": s.get("min_D"),
        "iterations": sol.stats.get("iterations"),
        "objective": sol.stats.get("objective"),
        "wall_time_s": sol.stats.get("wall_time_s"),
        "t_end_s": s.get("t_end_s"),
        "resim_error_um": sol.stats.get("resim_error_um"),
        "control": sol.control,
        "return_status": sol.stats.get("return_status"),
        "hint": sol.stats.get("hint"),
    }


@dataclass
class RunResult:
    """What one scenario run produced."""

    name: str
    out_dir: FsPath
    summary: dict[str, Any]
    explicit: Solution | None = None
    ocp: Solution | None = None
    interrupted: bool = False
    files: list[str] = field(default_factory=list)

    @property
    def ocp_ok(self) -> bool:
        """Whether the optimal control reached a solved status."""
        return self.ocp is not None and self.ocp.status in SUCCESS_STATUSES


class _Staging:
    """A folder assembled beside ``final`` and swapped in whole by :meth:`commit`.

    Until the swap, ``final`` (if any) is untouched; the swap itself runs with SIGINT
    deferred (see :func:`_sigint_deferred`), so Ctrl-C can never leave ``final`` missing
    or half-replaced. Everything in the folder is made readable as the umask allows
    (the temporary files and folder are created owner-only).
    """

    def __init__(self, final: FsPath) -> None:
        self.final = final
        final.parent.mkdir(parents=True, exist_ok=True)
        self.dir = FsPath(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent))

    def _publish_modes(self) -> None:
        mask = _umask()
        os.chmod(self.dir, 0o777 & ~mask)
        for root, dirs, files in os.walk(self.dir):
            for d in dirs:
                os.chmod(os.path.join(root, d), 0o777 & ~mask)
            for f in files:
                os.chmod(os.path.join(root, f), 0o666 & ~mask)

    def commit(self) -> None:
        """Swap the staged folder in; a Ctrl-C during the swap is raised after it."""
        self._publish_modes()
        with _sigint_deferred() as late:
            old = None
            if self.final.exists():
                old = self.final.with_name(f".{self.final.name}.old-{os.getpid()}")
                if old.exists():
                    shutil.rmtree(old)
                os.replace(self.final, old)
            os.replace(self.dir, self.final)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        if late:
            raise KeyboardInterrupt

    def discard(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def _umask() -> int:
    """The process umask (read by setting and restoring it)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def _sigint_deferred() -> Iterator[list[int]]:
    """Within the block a SIGINT is recorded in the yielded list instead of raised (the
    caller decides what to do after). Main thread only (elsewhere: no change)."""
    caught: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield caught
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        caught.append(signum)

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield caught
    finally:
        signal.signal(signal.SIGINT, previous if previous is not None else signal.SIG_DFL)


def _tag(sol: Solution, sc: Scenario) -> Solution:
    """Attach the path and horizon (for plots) if the method did not."""
    sol.stats.setdefault("path", sc.path.to_dict())
    sol.stats.setdefault("T_s", sc.T_s)
    return sol


def _save_figure(out: FsPath, name: str, write: Callable[[str], Any]) -> None:
    """Write a figure file through a hidden partial file renamed into place, so an
    interruption leaves no half-written figure (the partial one is removed)."""
    stem, suffix = os.path.splitext(name)
    partial = out / f".{stem}.partial{suffix}"
    try:
        write(os.fspath(partial))
        os.replace(partial, out / name)
    except BaseException:
        if partial.exists():
            partial.unlink()
        raise


def _figures(out: FsPath, sc: Scenario, sols: dict[str, Solution], gif: bool) -> list[str]:
    written = []
    n = len(sols)
    fig, axes = plt.subplots(1, n, figsize=(5.5 * n, 4.8), squeeze=False)
    for ax, (label, sol) in zip(axes[0], sols.items()):
        plots.snapshots(sol, ax=ax, title=f"{sc.name} — {label}: {sol.status}")
    fig.tight_layout()
    _save_figure(out, "snapshots.png", lambda f: fig.savefig(f, dpi=FIGURE_DPI))
    plt.close(fig)
    written.append("snapshots.png")
    for label, sol in sols.items():
        fig = plots.timeseries(sol, title=f"{sc.name} — {label}: {sol.status}")
        _save_figure(out, f"timeseries_{label}.png", lambda f: fig.savefig(f, dpi=FIGURE_DPI))
        plt.close(fig)
        written.append(f"timeseries_{label}.png")
    if gif:
        best = sols.get("ocp") or next(iter(sols.values()))
        _save_figure(out, "swimmer.gif", lambda f: plt.close(plots.animate(best, f)))
        written.append("swimmer.gif")
    return written


def solve_scenario(
    sc: Scenario,
    out_root: FsPath,
    settings: OcpSettings | None = None,
    progress: bool = True,
    gif: bool = True,
    log: Any = print,
) -> RunResult:
    """Explicit method, then the optimal control, then files in ``out_root/NAME``.

    Ctrl-C (KeyboardInterrupt, or an optimal control returned as "interrupted") stops
    the run: what exists is saved, summary.json says ``"status": "interrupted"`` (and
    ``"interrupted_during"``), and ``RunResult.interrupted`` is set. Any other exception
    discards the staged folder (the previous results stay) and propagates.
    """
    settings = sc.ocp if settings is None else settings
    problem = sc.problem(settings)
    stage = _Staging(out_root / sc.name)
    result = RunResult(sc.name, out_root / sc.name, {})
    sols: dict[str, Solution] = {}
    summary: dict[str, Any] = {
        "scenario": sc.to_dict(),
        "params": sc.params.to_dict(),
        "control": "piecewise_constant",
        "versions": versions(),
        "methods": {},
    }
    step = "explicit method"
    try:
        log(f"[{sc.name}] explicit method (exact tracking) over T = {sc.T_s:.4g} s ...")
        ex = _tag(sc.explicit_solution(problem.model), sc)
        sols["explicit"] = result.explicit = ex
        summary["methods"]["explicit"] = method_summary(ex)
        ex.save(stage.dir / "explicit")
        log(
            f"[{sc.name}] explicit: {ex.status} at t = {ex.t[-1]:.4g} s, energy {ex.energy_mT2_s:.4g} mT^2 s, "
            f"max |H| {ex.max_field_mT:.4g} mT"
        )
        g = settings.grid
        log(
            f"[{sc.name}] optimal control: mode {problem.mode}, N = {g.N}, {g.scheme} degree {g.degree}, "
            f"{g.elements} elements/interval, init {settings.init} ..."
        )
        step = "optimal control"
        init: Any = ex if settings.init == "explicit" else settings.init
        oc = _tag(solve(problem, g, init=init, ipopt=sc.ipopt(settings), progress=progress), sc)
        sols["ocp"] = result.ocp = oc
        summary["methods"]["ocp"] = method_summary(oc)
        oc.save(stage.dir / "ocp")
        if oc.status == INTERRUPTED_STATUS:
            result.interrupted = True
            summary["status"] = "interrupted"
            summary["interrupted_during"] = step
        else:
            log(
                f"[{sc.name}] ocp: {oc.status} in {oc.stats.get('iterations')} iterations, "
                f"{oc.stats.get('wall_time_s', float('nan')):.3g} s; objective {oc.stats.get('objective', float('nan')):.6g}, "
                f"energy {oc.energy_mT2_s:.4g} mT^2 s, re-simulated error {oc.stats.get('resim_error_um', float('nan')):.3g} um"
            )
        step = "figures"
        if not result.interrupted:
            result.files += _figures(stage.dir, sc, sols, gif)
    except KeyboardInterrupt:
        result.interrupted = True
        summary["status"] = "interrupted"
        summary["interrupted_during"] = step
        try:
            with _sigint_deferred():
                for label, sol in sols.items():
                    sol.save(stage.dir / label)
        except BaseException:
            stage.discard()
            raise
    except BaseException:
        stage.discard()
        raise
    summary.setdefault("status", "completed" if result.ocp_ok else "ocp_failed")
    result.summary = summary
    try:
        with _sigint_deferred() as late:
            atomic_write_text(stage.dir / "summary.json", to_json(summary))
        stage.commit()
    except BaseException:
        stage.discard()
        raise
    if late and not result.interrupted:  # Ctrl-C while writing: the results are whole, now stop
        raise KeyboardInterrupt
    return result


def compare_scenario(sc: Scenario, out_root: FsPath, progress: bool = True, log: Any = print) -> dict[str, Any]:
    """Exact tracking against the optimal control in its modes, and the Pareto sweep of
    energy against ε (tube mode, ε increasing, each tube warm-started from the optimum of
    the previous one, which is feasible for it); writes ``OUT/NAME/compare/``.

    Every run's problem is validated before any work. Ctrl-C stops the sweep: the rows
    computed so far are saved with ``"status": "interrupted"`` (no figures) and the
    returned table has ``"interrupted": True``.
    """
    base = sc.ocp
    runs: list[tuple[str, OcpSettings]] = [
        ("exact", base.with_overrides(mode="exact")),
        ("penalty", base.with_overrides(mode="penalty")),
    ]
    eps_list = sorted(sc.compare_eps_um)
    runs += [(f"tube eps={e:g}", base.with_overrides(mode="tube", eps_um=e)) for e in eps_list]
    problems = {label: sc.problem(settings) for label, settings in runs}  # bad input: before any work
    rows: dict[str, dict[str, Any]] = {}
    sols: dict[str, Solution] = {}
    ex: Solution | None = None
    interrupted = False
    try:
        ex = _tag(sc.explicit_solution(next(iter(problems.values())).model), sc)
        rows["explicit"] = method_summary(ex)
        previous_tube: Solution | None = None
        for label, settings in progress_bar(runs, len(runs), f"[{sc.name}] compare", enabled=progress):
            init: Any = ex if settings.init == "explicit" else settings.init
            if label.startswith("tube") and previous_tube is not None:
                # continuation in ε: the optimum of the next smaller tube is feasible here
                init = previous_tube
            sol = _tag(solve(problems[label], settings.grid, init=init, ipopt=sc.ipopt(settings)), sc)
            sols[label] = sol
            rows[label] = method_summary(sol)
            rows[label]["init"] = sol.stats.get("init")
            if label.startswith("tube") and sol.status in SUCCESS_STATUSES:
                previous_tube = sol
            if sol.status == INTERRUPTED_STATUS:
                interrupted = True
                break
    except KeyboardInterrupt:
        interrupted = True
    if interrupted and progress:
        sys.stderr.write("\n")
    table: dict[str, Any] = {
        "scenario": sc.name,
        "status": "interrupted" if interrupted else "completed",
        "rows": rows,
        "versions": versions(),
    }
    stage = _Staging(out_root / sc.name / "compare")
    try:
        with _sigint_deferred() as late:
            atomic_write_text(stage.dir / "comparison.json", to_json(table))
        if late:
            interrupted = True
            table["status"] = "interrupted"
            atomic_write_text(stage.dir / "comparison.json", to_json(table))
        if not interrupted and ex is not None:
            _compare_figures(stage.dir, sc, ex, sols, eps_list)
        stage.commit()
    except BaseException:
        stage.discard()
        raise
    table["interrupted"] = interrupted
    for label, row in rows.items():
        log(
            f"  {label:18s} {row['status']:28s} energy {_fmt(row['energy_mT2_s'])} mT^2 s  max|H| "
            f"{_fmt(row['max_field_mT'])} mT  err {_fmt(row['max_tracking_error_um'])} um  min D {_fmt(row['min_D'])}"
        )
    return table


def _fmt(v: Any) -> str:
    return "   n/a   " if v is None else f"{float(v):9.4g}"


def _compare_figures(out: FsPath, sc: Scenario, ex: Solution, sols: dict[str, Solution], eps_list: list[float]) -> None:
    fig, ax = plt.subplots(figsize=(6, 4.2))
    labels = ["explicit", *sols]
    energies = [ex.energy_mT2_s, *(s.energy_mT2_s for s in sols.values())]
    colours = ["0.5"] + ["tab:green" if s.status in SUCCESS_STATUSES else "tab:red" for s in sols.values()]
    ax.barh(labels, energies, color=colours)
    ax.set_xlabel("field energy ∫|H|² dt (mT² s)")
    ax.set_title(f"{sc.name}: exact tracking vs optimal control (red: not solved)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "comparison.png", dpi=FIGURE_DPI)
    plt.close(fig)
    if eps_list:
        tube = [(e, sols[f"tube eps={e:g}"]) for e in eps_list]
        fig, ax = plt.subplots(figsize=(6, 4.2))
        ok = [(e, s.energy_mT2_s) for e, s in tube if s.status in SUCCESS_STATUSES]
        if ok:
            ax.plot(*zip(*ok), "o-", label="tube optimum")
        if "exact" in sols:
            ax.axhline(sols["exact"].energy_mT2_s, color="tab:orange", ls="--", label="exact (collocation)")
        if ex.status == "completed":
            ax.axhline(ex.energy_mT2_s, color="0.4", ls=":", label="explicit method")
        ax.set_xscale("log")
        ax.set_xlabel("tube radius ε (μm)")
        ax.set_ylabel("energy (mT² s)")
        ax.set_title(f"{sc.name}: energy against tracking tolerance", fontsize=10)
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "pareto.png", dpi=FIGURE_DPI)
        plt.close(fig)
