"""Gait libraries: specifications as TOML files, the build, its files and figures.

A specification (``scenarios/data/gaits/NAME.toml``, or any .toml path) lists gait problems
for one swimmer under one bound; ``python -m scenarios gaits [NAME] --hmax MT`` finds the best
sinusoid under the bound (:func:`ocp.sinusoid.best_sinusoid`), solves the gait problems in
order (each warm-started from an earlier gait), verifies each by re-simulation and writes
``OUT/gaits/NAME_<Hmax>mT/``: ``library.json`` (the swimmer's params block, the baseline, the
verified gaits with their figures and the ratios against the baseline, the rejected ones
with the reason), one CSV per verified gait, ``rejected/NAME.csv`` for the others, the
figures and a GIF. The folder is assembled beside its destination and swapped in whole.

Format (units mT, s, μm, rad)::

    description = "..."
    hmax_mT = 50.0
    [swimmer]            # SwimmerParams fields (the Table values by default)
    [grid]               # ocp.collocation.Grid fields (one cycle), e.g. N = 40
    [sinusoid]           # optional: betas_rad = [...], periods_s = [...] of the baseline search
    [[gait]]             # one per gait, solved in order; the first is the reference
    name = "fastest"
    mode = "speed"       # speed | efficiency | primitive (see ocp.gait.GaitProblem)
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

import difflib
import math
import sys
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path as FsPath
from typing import Any

import matplotlib.pyplot as plt

from models.params import SwimmerParams
from models.swimmer import build_model
from ocp import gait_plots
from ocp.collocation import Grid
from ocp.gait import CycleGuess, Gait, GaitLibrary, GaitProblem, GaitSolver, VERIFY_CYCLES
from ocp.sinusoid import SEARCH_BETAS_RAD, SEARCH_PERIODS_TAU, SinusoidOrbit, best_sinusoid, steady_orbit
from ocp.files import StagedFolder, atomic_write_text, to_json
from scenarios.figures import FIGURE_DPI
from scenarios.figures import save_with as _save_figure
from scenarios.runner import versions

SPEC_DIR: str = "gaits"
"""Folder of the built-in specifications under ``scenarios/data``."""
DEFAULT_SPEC: str = "table"
SPEED_CURVE_HMAX_MT: tuple[float, ...] = (25.0, 50.0, 100.0, 200.0)
"""Bounds of the speed-against-Hmax figure (mT): a factor 8, from the quadratic regime
(0.05 H₀) to 0.39 H₀; a bound whose library is already built (same swimmer) is read from it."""
GIF_CYCLES: int = 3
"""Cycles of the reference gait in the GIF."""
ENTRY_KEYS: frozenset[str] = frozenset(
    {
        "name", "mode", "direction_rad", "direction_offset_rad", "turn_rad", "turn_radius_um", "period_s", "period",
        "period_bounds_s", "min_speed_um_per_s", "min_speed", "g", "delta", "alpha_margin_rad", "init",
    }
)
TOP_KEYS: frozenset[str] = frozenset({"description", "hmax_mT", "swimmer", "grid", "sinusoid", "gait", "regression"})
REGRESSION_KEYS: frozenset[str] = frozenset({"gaits", "N", "sinusoid_beta_rad", "sinusoid_period_s"})
GRID_KEYS: frozenset[str] = frozenset(f.name for f in fields(Grid))


class GaitSpecError(ValueError):
    """A gait specification that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class GaitSpec:
    """A validated gait specification (see the module doc)."""

    name: str
    description: str
    params: SwimmerParams
    hmax_mT: float
    grid: Grid
    entries: tuple[dict[str, Any], ...]
    sinusoid: dict[str, Any] = field(default_factory=dict)
    regression: dict[str, Any] | None = None
    source: str = ""
    alpha0_override: bool = False

    def with_overrides(self, hmax_mT: float | None = None, alpha0_rad: float | None = None) -> "GaitSpec":
        """A copy under another bound and/or rest angle α0 (the last joint's rest angle)."""
        out = self
        if hmax_mT is not None:
            if not (isinstance(hmax_mT, (int, float)) and math.isfinite(hmax_mT) and hmax_mT > 0):
                raise GaitSpecError(f"--hmax must be a positive number of mT, got {hmax_mT!r}")
            out = replace(out, hmax_mT=float(hmax_mT))
        if alpha0_rad is not None:
            rest = list(self.params.rest_angles_rad)
            rest[-1] = alpha0_rad
            try:
                out = replace(out, params=replace(self.params, rest_angles_rad=tuple(rest)), alpha0_override=True)
            except ValueError as err:
                raise GaitSpecError(f"--alpha0: {err}") from None
        return out

    @property
    def library_name(self) -> str:
        """The results folder's name: NAME_<Hmax>mT (and the rest angle if overridden)."""
        tag = f"{self.name}_{self.hmax_mT:g}mT"
        if self.alpha0_override:
            tag += f"_alpha0_{self.params.rest_angles_rad[-1]:.4g}rad"
        return tag

    def problem(self, entry: dict[str, Any], reference: Gait | None, sinusoid: SinusoidOrbit | None) -> GaitProblem:
        """The GaitProblem of one entry (relative keys resolved against ``reference``)."""
        kw: dict[str, Any] = {k: entry[k] for k in ("mode", "direction_rad", "turn_rad", "period_s", "period_bounds_s",
                                                     "min_speed_um_per_s", "g", "delta", "alpha_margin_rad") if k in entry}
        where = f"{self.source}: gait {entry['name']!r}"
        relative = [k for k in ("direction_offset_rad", "turn_radius_um") if k in entry] + (["period"] if "period" in entry else [])
        if relative and reference is None:
            raise GaitSpecError(f"{where}: {relative} need a reference gait (the first entry), which is not available")
        if "direction_offset_rad" in entry:
            kw["direction_rad"] = reference.direction_rad + entry["direction_offset_rad"]  # type: ignore[union-attr]
        if "turn_radius_um" in entry:
            kw["turn_rad"] = reference.distance_um / entry["turn_radius_um"]  # type: ignore[union-attr]
        if entry.get("period") == "reference":
            kw["period_s"] = reference.period_s  # type: ignore[union-attr]
        if entry.get("min_speed") == "sinusoid":
            if sinusoid is None:
                raise GaitSpecError(f"{where}: min_speed = 'sinusoid' needs the baseline")
            kw["min_speed_um_per_s"] = sinusoid.speed_um_per_s
        if "g" in kw:
            kw["g"] = tuple(kw["g"])
        if "period_bounds_s" in kw:
            kw["period_bounds_s"] = tuple(kw["period_bounds_s"])
        try:
            return GaitProblem(params=self.params, hmax_mT=self.hmax_mT, name=entry["name"], **kw)
        except ValueError as err:
            raise GaitSpecError(f"{where}: {err}") from None


def _number(src: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise GaitSpecError(f"{src}: {key} must be a finite number, got {value!r}")
    return float(value)


def _check_entry(src: str, i: int, entry: Any, names: list[str]) -> dict[str, Any]:
    where = f"{src}: [[gait]] #{i + 1}"
    if not isinstance(entry, dict):
        raise GaitSpecError(f"{where} must be a table, got {entry!r}")
    unknown = set(entry) - ENTRY_KEYS
    if unknown:
        raise GaitSpecError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(ENTRY_KEYS)}")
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
        close = difflib.get_close_matches(str(init), names, n=2)
        raise GaitSpecError(f"{where}: init {init!r} is not an earlier gait{'; did you mean ' + ', '.join(close) + '?' if close else ''}")
    return dict(entry)


def spec_from_dict(name: str, data: dict[str, Any], src: str = "<dict>") -> GaitSpec:
    """Build and validate a specification from the content of its TOML file."""
    unknown = set(data) - TOP_KEYS
    if unknown:
        raise GaitSpecError(f"{src}: unknown key(s) {sorted(unknown)}; allowed: {sorted(TOP_KEYS)}")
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
    spec = GaitSpec(name=name, description=str(data.get("description", "")), params=params, hmax_mT=hmax, grid=grid,
                    entries=tuple(entries), sinusoid=sin, regression=reg, source=src)
    # resolve what can be resolved without solving: absolute entries must make valid problems
    for e in entries:
        if not any(k in e for k in ("direction_offset_rad", "turn_radius_um", "period", "min_speed")):
            spec.problem(e, None, None)
    return spec


def _spec_files() -> dict[str, Any]:
    folder = resources.files("scenarios").joinpath("data", SPEC_DIR)
    return {e.name[: -len(".toml")]: e for e in folder.iterdir() if e.name.endswith(".toml")}


def spec_names() -> list[str]:
    """Names of the built-in specifications."""
    return sorted(_spec_files())


def load_spec(name: str) -> GaitSpec:
    """A built-in specification by name, or a .toml file by path."""
    if name.endswith(".toml"):
        p = FsPath(name)
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise GaitSpecError(f"gait specification {name!r} does not exist") from None
        except (OSError, UnicodeDecodeError) as err:
            raise GaitSpecError(f"gait specification {name!r} cannot be read: {err}") from None
        stem, src = p.stem, str(p)
    else:
        files = _spec_files()
        if name not in files:
            close = difflib.get_close_matches(name, list(files), n=3, cutoff=0.4)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise GaitSpecError(f"unknown gait specification {name!r}{hint} (known: {', '.join(sorted(files))})")
        text, stem, src = files[name].read_text(encoding="utf-8"), name, f"scenarios/data/{SPEC_DIR}/{name}.toml"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise GaitSpecError(f"{src}: not valid TOML: {err}") from None
    return spec_from_dict(stem, data, src)


# ---- the build --------------------------------------------------------------------------------
def comparison(gait: Gait, base: SinusoidOrbit) -> dict[str, float]:
    """Speed and energy-per-distance ratios of a gait against the baseline sinusoid."""
    return {
        "speed_ratio": gait.speed_um_per_s / base.speed_um_per_s,
        "energy_per_distance_ratio": gait.energy_per_distance_mT2_s_per_um / base.energy_per_distance_mT2_s_per_um,
    }


def baseline(spec: GaitSpec, log: Callable[[str], None] | None = None) -> tuple[SinusoidOrbit, dict[str, Any]]:
    """The best sinusoid under the spec's bound (the small search of ocp.sinusoid)."""
    model = build_model(spec.params)
    tau = spec.params.scales.time_s
    betas = spec.sinusoid.get("betas_rad", SEARCH_BETAS_RAD)
    periods = [p / tau for p in spec.sinusoid["periods_s"]] if "periods_s" in spec.sinusoid else SEARCH_PERIODS_TAU
    search = best_sinusoid(model, spec.hmax_mT, betas, periods, progress=log)
    return search.best, search.to_dict()


def solve_entries(
    spec: GaitSpec,
    base: SinusoidOrbit,
    names: list[str] | None = None,
    solver: GaitSolver | None = None,
    verify: bool = True,
    log: Callable[[str], None] = print,
    multistart: bool = True,
) -> list[Gait]:
    """Solve the spec's gaits in order (only ``names`` if given), each from its ``init``
    (default the previous one solved; the first from the baseline); returns every result,
    verified or not. An init that was not solved falls back to the previous gait solved.
    The reference (first) gait, when it starts from the baseline and ``multistart`` is on, is
    solved from several starts (:func:`reference_starts`) and the best verified kept."""
    gs = solver or GaitSolver(spec.params, spec.hmax_mT, spec.grid)
    done: dict[str, Gait] = {}
    out: list[Gait] = []
    reference: Gait | None = None
    previous: Gait | None = None
    for entry in spec.entries:
        if names is not None and entry["name"] not in names:
            continue
        problem = spec.problem(entry, reference, base)
        init_name = entry.get("init")
        if init_name == "sinusoid" or previous is None:
            init: Gait | CycleGuess = CycleGuess.from_sinusoid(base, gs.grid.N, spec.params)
            init_label = "sinusoid"
        else:
            start = done.get(init_name, previous) if init_name else previous
            init, init_label = start, start.name
        t0, c0 = time.perf_counter(), time.process_time()
        if multistart and reference is None and init_label == "sinusoid":
            init = reference_starts(spec, base, gs.grid.N)
            init_label = f"sinusoid and {len(init) - 1} square waves"
        g = gs.solve(problem, init, verify=verify)
        g = replace(g, stats={**dict(g.stats), "init": init_label, "entry_wall_s": time.perf_counter() - t0,
                              "entry_cpu_s": time.process_time() - c0})
        out.append(g)
        done[g.name] = g
        if g.stats.get("success"):
            previous = g
        if reference is None:
            reference = g
        rest = (g.verification or {}).get("from_rest") or {}
        log(
            f"  {g.name:12s} {('verified' if g.verified else 'REJECTED'):9s} {g.status:16s} {g.stats.get('iterations', -1):4d} it  "
            f"{g.speed_um_per_s:9.4g} um/s ({g.speed_um_per_s / base.speed_um_per_s:5.2f}x sinusoid)  "
            f"dir {g.direction_rad:+.3f} turn {g.turn_rad:+.4f} rad  P {g.period_s:.3g} s  "
            f"transient {rest.get('transient_cycles', '-')} cycles  {time.perf_counter() - t0:.1f} s"
            + ("" if g.verified else f"  [{(g.verification or {}).get('reason') or g.stats.get('hint', '')}]")
        )
    return out


SQUARE_STARTS: tuple[tuple[float, float], ...] = ((0.0, 0.5), (0.0, 1.0), (0.0, 2.0), (-0.1, 1.0), (0.1, 1.0))
"""Square-wave starts of the reference gait: (β offset rad, period factor) around the best
sinusoid's (β, P)."""


def reference_starts(spec: GaitSpec, base: SinusoidOrbit, n: int) -> list[CycleGuess]:
    """Starts of the reference gait: the best sinusoid's orbit projected on the grid, and the
    steady orbits of square waves (|H| = Hmax, flipping between (Bx, ±By)) around it, which
    have the bang-bang character of the optimal strokes (see ocp.gait)."""
    model = build_model(spec.params)
    starts = [CycleGuess.from_sinusoid(base, n, spec.params)]
    for dbeta, factor in SQUARE_STARTS:
        beta = min(base.beta_rad + dbeta, math.pi / 2)
        o = steady_orbit(model, spec.hmax_mT, beta, base.period_s * factor, waveform="square")
        starts.append(CycleGuess.from_sinusoid(o, n, spec.params))
    return starts


@dataclass
class LibraryRun:
    """What one library build produced."""

    out_dir: FsPath
    library: GaitLibrary
    rejected: list[Gait]
    interrupted: bool = False


def _library_meta(spec: GaitSpec, base: SinusoidOrbit, search: dict[str, Any], gaits: list[Gait], rejected: list[Gait], t_total: float) -> dict[str, Any]:
    return {
        "specification": spec.name,
        "source": spec.source,
        "description": spec.description,
        "grid": {f.name: getattr(spec.grid, f.name) for f in fields(Grid)},
        "verification_cycles": VERIFY_CYCLES,
        "comparison": {g.name: comparison(g, base) for g in gaits},
        "rejected": [{**g.summary(), "status": g.status, "reason": (g.verification or {}).get("reason") or g.stats.get("hint", ""),
                      "comparison": comparison(g, base), "file": f"rejected/{g.name}.csv" if g.Z is not None else None}
                     for g in rejected],
        "sinusoid_search": search["search"],
        "build_wall_s": t_total,
        "versions": versions(),
    }


def build_library(
    spec: GaitSpec, out_root: FsPath, *, gif: bool = True, progress: bool = True, log: Callable[[str], None] = print
) -> LibraryRun:
    """Baseline, gaits, verification, files and figures in ``out_root/gaits/LIBRARY_NAME``.

    Ctrl-C stops the build: the gaits finished so far are saved, ``meta.status`` is
    "interrupted" and ``LibraryRun.interrupted`` is set.
    """
    say = log if progress else (lambda _s: None)
    t0 = time.perf_counter()
    final = FsPath(out_root) / "gaits" / spec.library_name
    stage = StagedFolder(final)
    gaits: list[Gait] = []
    results: list[Gait] = []
    interrupted = False
    base: SinusoidOrbit | None = None
    search: dict[str, Any] = {"search": []}
    try:
        say(f"[{spec.library_name}] best sinusoid under |H| <= {spec.hmax_mT:g} mT ...")
        base, search = baseline(spec, log=say)
        say(f"  sinusoid  beta {base.beta_rad:.3f} rad, P {base.period_s:.3g} s: {base.speed_um_per_s:.4g} um/s, "
            f"{base.energy_per_distance_mT2_s_per_um:.4g} mT^2 s/um, transient {base.transient_cycles} cycles from rest")
        say(f"[{spec.library_name}] {len(spec.entries)} gaits on N = {spec.grid.N} intervals per cycle ...")
        results = solve_entries(spec, base, log=say)
    except KeyboardInterrupt:
        interrupted = True
    if base is None:
        stage.discard()
        raise KeyboardInterrupt
    try:
        gaits = [g for g in results if g.verified]
        rejected = [g for g in results if not g.verified]
        meta = _library_meta(spec, base, search, gaits, rejected, time.perf_counter() - t0)
        meta["status"] = "interrupted" if interrupted else "completed"
        lib = GaitLibrary(params=spec.params, hmax_mT=spec.hmax_mT, gaits=tuple(gaits), baseline=base.to_dict(), meta=meta)
        lib.save(stage.dir)
        for g in rejected:
            if g.Z is not None:
                atomic_write_text(stage.dir / "rejected" / f"{g.name}.csv", g.solution().to_csv_text())
        if gaits and not interrupted:
            _library_figures(stage.dir, lib, gif)
        stage.commit()
    except BaseException:
        stage.discard()
        raise
    say(f"[{spec.library_name}] {len(gaits)} verified, {len(rejected)} rejected; results in {final}/ ({time.perf_counter() - t0:.0f} s)")
    return LibraryRun(final, lib, rejected, interrupted)


def _library_figures(out: FsPath, lib: GaitLibrary, gif: bool) -> None:
    ref = lib.gaits[0]
    fig = gait_plots.shape_loops(lib.gaits, title=f"shape loops, Hmax = {lib.hmax_mT:g} mT, over contours of D (units D0)")
    _save_figure(out, "shape_loops.png", lambda f: fig.savefig(f, dpi=FIGURE_DPI))
    plt.close(fig)
    for g in lib.gaits:
        if g is ref or g.name in ("efficient",):
            fig = gait_plots.field_loop(g)
            _save_figure(out, f"field_loop_{g.name}.png", lambda f: fig.savefig(f, dpi=FIGURE_DPI))
            plt.close(fig)
            fig = gait_plots.cycle_snapshots(g)
            _save_figure(out, f"snapshots_{g.name}.png", lambda f: fig.savefig(f, dpi=FIGURE_DPI))
            plt.close(fig)
    if gif:
        t, Z = ref.simulate_cycles(GIF_CYCLES)
        _save_figure(out, "swimmer.gif", lambda f: plt.close(gait_plots.animate_cycles(
            ref.params, t, Z, f, title=f"{ref.name}, {GIF_CYCLES} cycles,")))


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
            g = solve_entries(replace(s, entries=(first,)), base, log=say)[0]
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
    fig = gait_plots.speed_vs_hmax(rows, title=f"{spec.name}: fastest optimal gait and best sinusoid")
    _save_figure(out, "speed_vs_hmax.png", lambda f: fig.savefig(f, dpi=FIGURE_DPI))
    plt.close(fig)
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


EXIT_SOLVER_FAILED: int = 1
"""Exit status when a library's reference gait was not solved (Ipopt failed)."""
EXIT_UNVERIFIED: int = 3
"""Exit status when it was solved but its re-simulation disagreed (rejected)."""


def cmd_gaits(args: Any) -> int:
    """``python -m scenarios gaits``: one library per --hmax (default the spec's bound), and
    with --speed-curve the speed-against-Hmax figure. Exit 0 when every library has its
    reference gait verified, 3 when a reference gait was solved but not verified, 1 when one was
    not solved, 130 when interrupted (what exists is saved): the statuses of ``solve``."""
    spec = load_spec(args.spec).with_overrides(alpha0_rad=args.alpha0_rad)
    bounds = args.hmax_mT or [spec.hmax_mT]
    specs = [spec.with_overrides(hmax_mT=h) for h in bounds]  # bad bounds fail here, before any work
    log = (lambda _s: None) if args.quiet else (lambda s: print(s, flush=True))
    status = 0
    for s in specs:
        run = build_library(s, args.out, gif=not args.no_gif, progress=not args.quiet, log=log)
        print(f"[{s.library_name}] {len(run.library.gaits)} gaits verified, {len(run.rejected)} rejected: {run.out_dir}/")
        if run.interrupted:
            return 130
        ref = s.entries[0]["name"]
        if ref not in [g.name for g in run.library.gaits]:
            solved = any(g.name == ref and g.stats.get("success") for g in run.rejected)
            print(f"[{s.library_name}] the reference gait {ref!r} was "
                  + ("solved but not verified" if solved else "not solved"), file=sys.stderr)
            status = max(status, EXIT_UNVERIFIED if solved else EXIT_SOLVER_FAILED)
    if args.speed_curve:
        speed_curve(spec, SPEED_CURVE_HMAX_MT, args.out, progress=not args.quiet, log=log)
        print(f"speed against Hmax in {FsPath(args.out) / 'gaits'}/speed_vs_hmax.png")
    return status


__all__ = ["GaitSpec", "GaitSpecError", "LibraryRun", "build_library", "cmd_gaits", "comparison", "load_spec", "solve_entries",
           "spec_from_dict", "spec_names", "speed_curve"]
