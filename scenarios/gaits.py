"""The ``gaits`` command: gait specifications as TOML files, and a library's files and figures.

A specification (``scenarios/data/gaits/NAME.toml``, or any .toml path) lists gait problems
for one swimmer under one bound; ``python -m scenarios gaits [NAME] --hmax MT`` builds the
library (:func:`ocp.gait.build_library`: the best sinusoid under the bound, the gait problems
in order, each warm-started from an earlier gait and verified by re-simulation) and writes
``OUT/gaits/NAME_<Hmax>mT/`` through the run skeleton (:func:`scenarios.staging.staged_run`):
``library.json`` (the swimmer's params block, the baseline, the verified gaits with their
figures, verdict records and the ratios against the baseline, the rejected ones with the
reason), one CSV per verified gait, ``rejected/NAME.csv`` for the others, ``summary.json``
(status, verified and rejected gaits with their verdicts, skipped figures), then the figures
and a GIF (results are saved before figures are drawn; a figure that does not apply, such as
the shape loops of a swimmer with more than two joints, is skipped with a note). Ctrl-C or
SIGTERM: the gaits finished so far are saved, the library marked "interrupted", exit 130.

Format (units mT, s, μm, rad)::

    description = "..."
    hmax_mT = 50.0
    multistart = true    # the reference gait from the sinusoid and five square waves (false: the sinusoid only)
    [swimmer]            # SwimmerParams fields (the Table values by default)
    [grid]               # ocp.grid.Grid fields (one cycle), e.g. N = 40
    [sinusoid]           # optional: betas_rad = [...], periods_s = [...] of the baseline search
    [[gait]]             # one per gait, solved in order; the first is the reference
    name = "fastest"
    mode = "speed"       # speed | efficiency | primitive (see ocp.gait.problem.GaitProblem)
    direction_rad = 0.9  # or direction_offset_rad: relative to the reference's direction of travel
    turn_rad = 0.0       # or turn_radius_um: dtheta = (reference distance per cycle) / R, R > 0 left
    period_s = 1e-4      # or period = "reference", or period_bounds_s = [min, max]; default free
    min_speed_um_per_s = 600.0   # efficiency mode; or min_speed = "sinusoid" (the baseline's speed)
    g = [dx_um, dy_um, dtheta_rad]   # primitive mode
    delta = 0.05         # and alpha_margin_rad, as in GaitProblem
    init = "fastest"     # the gait to start from (default: the previous entry; "sinusoid")
    [regression]         # optional: gaits = [two names], N = 24, sinusoid_beta_rad, sinusoid_period_s
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from pathlib import Path as FsPath
from typing import Any

import matplotlib.pyplot as plt

from models.params import SwimmerParams
from ocp.files import atomic_write_text, to_json
from ocp.gait import GaitLibrary, GaitSpec, LibraryBuild, baseline, solve_entries
from ocp.gait import plots as gait_plots
from ocp.gait.library import COMPLETED, LIBRARY_FILE, gait_csv_text
from ocp.gait.record import Gait
from ocp.grid import Grid
from ocp.interrupts import check_stop
from scenarios.exit_codes import EXIT_INTERRUPTED, EXIT_OK, EXIT_SOLVER_FAILED, EXIT_UNVERIFIED, worst
from scenarios.figures import save_figure, save_figures, save_with
from scenarios.runner import versions
from scenarios.specs import SpecError, builtin_names, number, read_builtin, read_toml, suggestion
from scenarios.staging import staged_run

SPEC_FOLDER: str = "data/gaits"
"""Folder of the built-in specifications under the ``scenarios`` package."""
DEFAULT_SPEC: str = "table"
SPEED_CURVE_HMAX_MT: tuple[float, ...] = (25.0, 50.0, 100.0, 200.0)
"""Bounds of the speed-against-Hmax figure (mT): a factor 8, from the quadratic regime
(0.05 H₀) to 0.39 H₀; a bound whose library is already built (same swimmer) is read from it."""
GIF_CYCLES: int = 3
"""Cycles of the reference gait in the GIF."""
DETAILED_FIGURES: tuple[str, ...] = ("efficient",)
"""Gaits besides the reference whose field loop and snapshots are drawn."""
ENTRY_KEYS: frozenset[str] = frozenset(
    {
        "name", "mode", "direction_rad", "direction_offset_rad", "turn_rad", "turn_radius_um", "period_s", "period",
        "period_bounds_s", "min_speed_um_per_s", "min_speed", "g", "delta", "alpha_margin_rad", "init",
    }
)
TOP_KEYS: frozenset[str] = frozenset({"description", "hmax_mT", "multistart", "swimmer", "grid", "sinusoid", "gait", "regression"})
REGRESSION_KEYS: frozenset[str] = frozenset({"gaits", "N", "sinusoid_beta_rad", "sinusoid_period_s"})
GRID_KEYS: frozenset[str] = frozenset(f.name for f in fields(Grid))


class GaitSpecError(SpecError):
    """A gait specification that cannot be used; the message names the file and the key."""


def _number(src: str, key: str, value: Any) -> float:
    """A finite number (GaitSpecError naming ``key`` otherwise)."""
    try:
        return number(src, key, value)
    except SpecError as err:
        raise GaitSpecError(str(err)) from None


def _known_keys(where: str, table: dict[str, Any], allowed: frozenset[str]) -> None:
    """GaitSpecError naming the first unknown key of ``table``, with the closest allowed ones."""
    for key in table:
        if key not in allowed:
            raise GaitSpecError(f"{where}: unknown key {key!r}{suggestion(key, allowed)} (allowed: {', '.join(sorted(allowed))})")


def _check_entry(src: str, i: int, entry: Any, names: list[str]) -> dict[str, Any]:
    where = f"{src}: [[gait]] #{i + 1}"
    if not isinstance(entry, dict):
        raise GaitSpecError(f"{where} must be a table, got {entry!r}")
    _known_keys(where, entry, ENTRY_KEYS)
    if "name" not in entry or not isinstance(entry["name"], str):
        raise GaitSpecError(f"{where}: a name (string) is required")
    where = f"{src}: gait {entry['name']!r}"
    if entry["name"] in names:
        raise GaitSpecError(f"{where}: the name is used twice")
    for a, b in (("direction_rad", "direction_offset_rad"), ("turn_rad", "turn_radius_um"), ("period_s", "period"),
                 ("min_speed_um_per_s", "min_speed")):
        if a in entry and b in entry:
            raise GaitSpecError(f"{where}: give {a} or {b}, not both")
    for key in ("direction_rad", "direction_offset_rad", "turn_rad", "turn_radius_um", "period_s", "min_speed_um_per_s",
                "delta", "alpha_margin_rad"):
        if key in entry:
            entry[key] = _number(where, key, entry[key])
    if "turn_radius_um" in entry and entry["turn_radius_um"] == 0:
        raise GaitSpecError(f"{where}: turn_radius_um must be non-zero (use turn_rad for turning in place)")
    if "period" in entry and entry["period"] != "reference":
        raise GaitSpecError(f"{where}: period must be 'reference' (or give period_s), got {entry['period']!r}")
    if "min_speed" in entry and entry["min_speed"] != "sinusoid":
        raise GaitSpecError(f"{where}: min_speed must be 'sinusoid' (or give min_speed_um_per_s), got {entry['min_speed']!r}")
    init = entry.get("init")
    if init is not None and init != "sinusoid" and init not in names:
        raise GaitSpecError(f"{where}: init {init!r} is not an earlier gait{suggestion(str(init), names)}")
    return dict(entry)


def spec_from_dict(name: str, data: dict[str, Any], src: str = "<dict>") -> GaitSpec:
    """Build and validate a specification from the content of its TOML file."""
    _known_keys(src, data, TOP_KEYS)
    try:
        params = SwimmerParams.from_dict(data["swimmer"]) if "swimmer" in data else SwimmerParams.paper()
    except (TypeError, ValueError) as err:
        raise GaitSpecError(f"{src}: [swimmer] {err}") from None
    if "hmax_mT" not in data:
        raise GaitSpecError(f"{src}: missing required key 'hmax_mT'")
    hmax = _number(src, "hmax_mT", data["hmax_mT"])
    if hmax <= 0:
        raise GaitSpecError(f"{src}: hmax_mT must be positive, got {hmax!r}")
    grid_tab = data.get("grid", {})
    if not isinstance(grid_tab, dict) or set(grid_tab) - GRID_KEYS:
        raise GaitSpecError(f"{src}: [grid] must be a table of {sorted(GRID_KEYS)}, got {grid_tab!r}")
    try:
        grid = Grid(**grid_tab)
    except (TypeError, ValueError) as err:
        raise GaitSpecError(f"{src}: [grid] {err}") from None
    raw = data.get("gait", [])
    if not isinstance(raw, list) or not raw:
        raise GaitSpecError(f"{src}: at least one [[gait]] table is required")
    entries: list[dict[str, Any]] = []
    for i, e in enumerate(raw):
        entries.append(_check_entry(src, i, e, [x["name"] for x in entries]))
    sin = data.get("sinusoid", {})
    if not isinstance(sin, dict) or set(sin) - {"betas_rad", "periods_s"}:
        raise GaitSpecError(f"{src}: [sinusoid] may hold betas_rad and periods_s (lists), got {sin!r}")
    for key in sin:
        if not isinstance(sin[key], list) or not sin[key]:
            raise GaitSpecError(f"{src}: [sinusoid] {key} must be a non-empty list")
        sin[key] = [_number(src, f"[sinusoid] {key}", v) for v in sin[key]]
    reg = data.get("regression")
    if reg is not None:
        if not isinstance(reg, dict) or set(reg) - REGRESSION_KEYS:
            raise GaitSpecError(f"{src}: [regression] may hold {sorted(REGRESSION_KEYS)}, got {reg!r}")
        known = [e["name"] for e in entries]
        bad = [g for g in reg.get("gaits", []) if g not in known]
        if bad or not reg.get("gaits"):
            raise GaitSpecError(f"{src}: [regression] gaits must name gaits of the file, got {reg.get('gaits')!r}")
        if reg["gaits"][0] != known[0] and any(("direction_offset_rad" in e or "turn_radius_um" in e or "period" in e)
                                                for e in entries if e["name"] in reg["gaits"]):
            raise GaitSpecError(f"{src}: [regression] gaits with relative keys need the reference {known[0]!r} first")
        for key in ("sinusoid_beta_rad", "sinusoid_period_s"):
            if key not in reg:
                raise GaitSpecError(f"{src}: [regression] needs {key} (a fixed initial sinusoid)")
            reg[key] = _number(src, f"[regression] {key}", reg[key])
    multistart = data.get("multistart", True)
    if not isinstance(multistart, bool):
        raise GaitSpecError(f"{src}: multistart must be true or false, got {multistart!r}")
    spec = GaitSpec(name=name, description=str(data.get("description", "")), params=params, hmax_mT=hmax, grid=grid,
                    entries=tuple(entries), sinusoid=sin, regression=reg, source=src, multistart=multistart)
    # resolve what can be resolved without solving: absolute entries must make valid problems
    for e in entries:
        if not any(k in e for k in ("direction_offset_rad", "turn_radius_um", "period", "min_speed")):
            try:
                spec.problem(e, None, None)
            except ValueError as err:
                raise GaitSpecError(str(err)) from None
    return spec


def spec_names() -> list[str]:
    """Names of the built-in specifications."""
    return builtin_names(SPEC_FOLDER)


def load_spec(name: str) -> GaitSpec:
    """A built-in specification by name, or a .toml file by path."""
    if name.endswith(".toml"):
        data, src, stem = read_toml(name, "gait specification"), name, FsPath(name).stem
    else:
        (data, src), stem = read_builtin(SPEC_FOLDER, name, "gait specification"), name
    return spec_from_dict(stem, data, src)


# ---- the library's files ------------------------------------------------------------------------
def _save_library(folder: FsPath, build: LibraryBuild, summary: dict[str, Any]) -> None:
    """library.json, the verified gaits' CSVs and rejected/NAME.csv for the others (results
    before figures), and the summary's account of them."""
    lib = build.library()
    lib = replace(lib, meta={**dict(lib.meta), "versions": versions()})
    lib.save(folder)
    for g in build.rejected:
        if g.Z is not None:
            atomic_write_text(folder / "rejected" / f"{g.name}.csv", gait_csv_text(g))
    summary.update(_account(build))


def _account(build: LibraryBuild) -> dict[str, Any]:
    """What summary.json says of a build: the verified and the rejected gaits, and why."""
    return {
        "library_status": COMPLETED if build.finished else "interrupted",
        "verified": [g.name for g in build.verified],
        "rejected": [{"name": g.name, "status": g.status, "verdict": g.verdict,
                      "state": "" if g.judgement is None else g.judgement.state} for g in build.rejected],
        "exit_code": library_exit_code(build),
    }


def _save_what_exists(folder: FsPath, build: LibraryBuild, summary: dict[str, Any]) -> None:
    """On a stop: the library of the gaits finished so far (none before the baseline exists)."""
    if build.base is None:
        summary["library_status"] = "not built: stopped during the sinusoid baseline"
        return
    if not (folder / LIBRARY_FILE).exists() or not build.finished:
        _save_library(folder, build, summary)


def _figure_makers(lib: GaitLibrary) -> list[tuple[str, Callable[[], Any]]]:
    """(file name, maker) of the library's figures (see :mod:`ocp.gait.plots`)."""
    title = f"shape loops, Hmax = {lib.hmax_mT:g} mT, over contours of D (units D0)"
    makers: list[tuple[str, Callable[[], Any]]] = [("shape_loops.png", lambda: gait_plots.shape_loops(lib.gaits, title=title))]
    ref = lib.gaits[0]
    for g in lib.gaits:
        if g is ref or g.name in DETAILED_FIGURES:
            makers.append((f"field_loop_{g.name}.png", lambda g=g: gait_plots.field_loop(g)))
            makers.append((f"snapshots_{g.name}.png", lambda g=g: gait_plots.cycle_snapshots(g)))
    return makers


def _gif(folder: FsPath, ref: Gait) -> str:
    """swimmer.gif: GIF_CYCLES cycles of the reference gait from its start state."""
    check_stop("the GIF")
    t, Z = ref.simulate_cycles(GIF_CYCLES)
    return save_with(folder, "swimmer.gif", lambda f: plt.close(gait_plots.animate_cycles(
        ref.params, t, Z, f, title=f"{ref.name}, {GIF_CYCLES} cycles,")))


def library_exit_code(build: LibraryBuild) -> int:
    """What the user asked for is a library of verified gaits: EXIT_OK with at least one,
    EXIT_UNVERIFIED when gaits were solved but none verified, EXIT_SOLVER_FAILED when none
    was solved (the rejected ones, and why, are in the summary either way)."""
    if build.verified:
        return EXIT_OK
    return EXIT_UNVERIFIED if any(g.stats.get("success") for g in build.results) else EXIT_SOLVER_FAILED


@dataclass
class LibraryRun:
    """What one ``gaits`` run of one bound produced: the folder, the build, the summary."""

    out_dir: FsPath
    build: LibraryBuild
    summary: dict[str, Any]
    interrupted: bool = False

    @property
    def library(self) -> GaitLibrary:
        """The library as saved (the verified gaits)."""
        return self.build.library()

    @property
    def rejected(self) -> list[Gait]:
        """The gaits not verified, each with its verdict."""
        return self.build.rejected


def build_library(spec: GaitSpec, out_root: FsPath, *, gif: bool = True, progress: bool = True,
                  log: Callable[[str], None] = print) -> LibraryRun:
    """Build the library of ``spec`` (:class:`ocp.gait.LibraryBuild`) into
    ``out_root/gaits/LIBRARY_NAME`` (the run skeleton: staged, swapped in whole): the results,
    then the figures and the GIF. On Ctrl-C or SIGTERM the gaits finished so far are saved,
    the library marked "interrupted" and ``LibraryRun.interrupted`` set."""
    say = log if progress else None
    final = FsPath(out_root) / "gaits" / spec.library_name
    build = LibraryBuild(spec)
    summary: dict[str, Any] = {"command": "gaits", "specification": spec.name, "library": spec.library_name,
                               "hmax_mT": spec.hmax_mT, "status": "running"}
    with staged_run(final, summary) as run:
        run.on_stop(lambda: _save_what_exists(run.dir, build, summary))
        build.run(say, on_step=run.enter)
        run.enter("saving the library")
        _save_library(run.dir, build, summary)
        lib = build.library()
        if lib.gaits:
            run.enter("figures")
            written, skipped = save_figures(run.dir, _figure_makers(lib), say or (lambda _s: None))
            if gif:
                written.append(_gif(run.dir, lib.gaits[0]))
            summary.update({"figures": written, "figures_skipped": skipped})
        summary["status"] = COMPLETED
    if say is not None and not run.interrupted:
        say(f"[{spec.library_name}] {len(build.verified)} verified, {len(build.rejected)} rejected; results in {final}/")
    return LibraryRun(final, build, summary, run.interrupted)


def speed_curve(spec: GaitSpec, hmax_list: tuple[float, ...], out_root: FsPath, *, progress: bool = True,
                log: Callable[[str], None] = print) -> list[dict[str, Any]]:
    """The reference gait and the best sinusoid at each bound: ``OUT/gaits/speed_vs_hmax.json``
    and ``.png`` (a gait counts only if verified; unverified points are drawn as crosses)."""
    say = log if progress else (lambda _s: None)
    rows = []
    first = spec.entries[0]
    for h in hmax_list:
        s = spec.with_overrides(hmax_mT=h)
        built = _built_reference(s, FsPath(out_root))
        if built is not None:
            g, base_d = built
            source = f"gaits/{s.library_name}/library.json"
        else:
            base, _ = baseline(s)
            g = solve_entries(replace(s, entries=(first,)), base, log=say if progress else None)[0]
            base_d, source = base.to_dict(), "solved"
        v_s, e_s = float(base_d["speed_um_per_s"]), float(base_d["energy_per_distance_mT2_s_per_um"])
        rows.append({"hmax_mT": h, "gait": g.name, "gait_speed_um_per_s": g.speed_um_per_s, "gait_verified": bool(g.verified),
                     "gait_period_s": g.period_s, "gait_energy_per_distance_mT2_s_per_um": g.energy_per_distance_mT2_s_per_um,
                     "sinusoid_speed_um_per_s": v_s, "sinusoid_beta_rad": float(base_d["beta_rad"]),
                     "sinusoid_period_s": float(base_d["period_s"]), "sinusoid_energy_per_distance_mT2_s_per_um": e_s,
                     "speed_ratio": g.speed_um_per_s / v_s, "energy_per_distance_ratio": g.energy_per_distance_mT2_s_per_um / e_s,
                     "source": source})
        say(f"  Hmax {h:g} mT: gait {g.speed_um_per_s:.4g} um/s ({'verified' if g.verified else 'not verified'}), "
            f"sinusoid {v_s:.4g} um/s, ratio {rows[-1]['speed_ratio']:.2f} ({source})")
    out = FsPath(out_root) / "gaits"
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "speed_vs_hmax.json", to_json({"specification": spec.name, "params": spec.params.to_dict(), "rows": rows}))
    save_figure(out, "speed_vs_hmax.png", gait_plots.speed_vs_hmax(rows, title=f"{spec.name}: fastest optimal gait and best sinusoid"))
    return rows


def _built_reference(spec: GaitSpec, out_root: FsPath) -> tuple[Gait, dict[str, Any]] | None:
    """The verified reference gait and the baseline of an already built, completed library of
    ``spec`` (same specification, swimmer and bound) under ``out_root``, or None."""
    folder = out_root / "gaits" / spec.library_name
    if not (folder / "library.json").exists():
        return None
    try:
        lib = GaitLibrary.load(folder)
    except ValueError:
        return None
    ref = spec.entries[0]["name"]
    same = (lib.params == spec.params and lib.hmax_mT == spec.hmax_mT and lib.baseline is not None
            and lib.meta.get("specification") == spec.name and lib.meta.get("status") == "completed")
    found = [g for g in lib.gaits if g.name == ref and g.verified]
    return (found[0], dict(lib.baseline)) if same and found else None  # type: ignore[arg-type]


def cmd_gaits(args: Any) -> int:
    """``python -m scenarios gaits``: one library per --hmax (default the spec's bound), and
    with --speed-curve the speed-against-Hmax figure. Exit 0 when every library has verified
    gaits, 3 when one has gaits solved but none verified, 1 when none was solved, 130 when
    interrupted (what exists is saved): the statuses of scenarios.exit_codes."""
    spec = load_spec(args.spec).with_overrides(alpha0_rad=args.alpha0_rad)
    bounds = args.hmax_mT or [spec.hmax_mT]
    specs = [spec.with_overrides(hmax_mT=h) for h in bounds]  # bad bounds fail here, before any work
    log = (lambda _s: None) if args.quiet else (lambda s: print(s, flush=True))
    codes: list[int] = []
    for s in specs:
        run = build_library(s, FsPath(args.out), gif=not args.no_gif, progress=not args.quiet, log=log)
        print(f"[{s.library_name}] {len(run.build.verified)} gaits verified, {len(run.rejected)} rejected"
              f"{' (interrupted)' if run.interrupted else ''}: {run.out_dir}/")
        for g in run.rejected:
            print(f"[{s.library_name}] rejected {g.name}: {g.verdict}", file=sys.stderr)
        if run.interrupted:
            return EXIT_INTERRUPTED
        codes.append(library_exit_code(run.build))
    if args.speed_curve:
        speed_curve(spec, SPEED_CURVE_HMAX_MT, args.out, progress=not args.quiet, log=log)
        print(f"speed against Hmax in {FsPath(args.out) / 'gaits'}/speed_vs_hmax.png")
    return worst(codes)


__all__ = ["GaitSpecError", "LibraryRun", "build_library", "cmd_gaits", "library_exit_code", "load_spec", "spec_from_dict",
           "spec_names", "speed_curve"]
