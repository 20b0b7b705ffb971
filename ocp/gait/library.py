"""Gait libraries: the record (:class:`GaitLibrary`, saved as library.json and one CSV per
gait), the specification of a library (:class:`GaitSpec`) and the algorithm that builds one
(:func:`build_library`: the sinusoid baseline, then each gait problem in order, warm-started
from an earlier gait, solved and verified).

Nothing here writes a results folder: :func:`build_library` returns the library, its meta
and the rejected gaits; the command line (:mod:`scenarios.gaits`) writes the files. The build
holds its own stop guard (:func:`ocp.interrupts.stop_on_signals`): a stop request ends it at
the next safe point with StopRequested, and what was finished stays in its
:class:`LibraryBuild` (never a gait "rejected" because of the stop). Physical units.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from models.params import SwimmerParams
from models.swimmer import build_model
from models.validation import positive_number
from ocp.files import atomic_write_text, to_json
from ocp.gait.guess import CycleGuess
from ocp.gait.problem import GaitProblem
from ocp.gait.record import Gait
from ocp.gait.sinusoid import SEARCH_BETAS_RAD, SEARCH_PERIODS_TAU, SinusoidOrbit, best_sinusoid, steady_orbit
from ocp.gait.solver import GaitSolver
from ocp.gait.verify import VERIFY_CYCLES
from ocp.grid import Grid
from ocp.interrupts import check_stop, stop_on_signals
from ocp.progress import Progress
from ocp.verdict import Verdict

LIBRARY_FILE: str = "library.json"
"""The library's record in its folder."""
LIBRARY_FORMAT_VERSION: int = 1
"""Version of library.json's layout (the judgement record is an added key, not a new layout)."""
FIELD_ROW_COMMENT: str = "# field held per row: Hx,Hy (lab frame)"
"""How every gait CSV begins (the product's convention line, ``Solution.csv_convention``): the
columns Hx, Hy hold the applied field on [t_k, t_{k+1}) in the lab frame, which for a cycle
started at heading 0 is the frame of S1 at the cycle start (H_par, H_perp are those rows seen
from S1 at t_k). numpy's and pandas' readers skip it as a comment."""
SQUARE_STARTS: tuple[tuple[float, float], ...] = ((0.0, 0.5), (0.0, 1.0), (0.0, 2.0), (-0.1, 1.0), (0.1, 1.0))
"""Square-wave starts of the reference gait: (β offset rad, period factor) around the best
sinusoid's (β, P)."""
COMPLETED: str = "completed"
"""meta["status"] of a library whose every gait problem was solved (and verified or rejected)."""
INTERRUPTED: str = "interrupted"
"""meta["status"] of a library stopped by Ctrl-C or SIGTERM: the gaits finished before."""


@dataclass(frozen=True, eq=False)
class GaitLibrary:
    """Gaits of one swimmer under one bound (the input of the long-path planner).

    Attributes:
        params: the swimmer.
        hmax_mT: the bound (mT).
        gaits: the verified gaits.
        baseline: the best classic oscillating field under the same bound (see
            :mod:`ocp.gait.sinusoid`), JSON-ready, or None.
        meta: anything else worth keeping (rejected gaits, timings, versions), JSON-ready.
    """

    params: SwimmerParams
    hmax_mT: float
    gaits: tuple[Gait, ...]
    baseline: Mapping[str, Any] | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "hmax_mT", positive_number("hmax_mT", self.hmax_mT))
        gaits = tuple(self.gaits)
        names = [g.name for g in gaits]
        if len(set(names)) != len(names):
            raise ValueError(f"gait names must be unique, got {names}")
        for g in gaits:
            if not isinstance(g, Gait):
                raise ValueError(f"gaits must be Gait records, got {type(g).__name__}")
            if g.params != self.params:
                raise ValueError(f"gait {g.name!r} is for another swimmer than the library's")
        object.__setattr__(self, "gaits", gaits)

    def __getitem__(self, name: str) -> Gait:
        for g in self.gaits:
            if g.name == name:
                return g
        raise KeyError(f"no gait {name!r} in the library (gaits: {[g.name for g in self.gaits]})")

    def fastest(self) -> Gait:
        """The gait of largest mean speed."""
        if not self.gaits:
            raise ValueError("the library has no gaits")
        return max(self.gaits, key=lambda g: g.speed_um_per_s)

    def to_dict(self) -> dict[str, Any]:
        """The content of library.json."""
        return {
            "format_version": LIBRARY_FORMAT_VERSION,
            "params": self.params.to_dict(),
            "hmax_mT": self.hmax_mT,
            "units": {"t": "s", "x": "um", "y": "um", "angles": "rad", "H": "mT", "energy": "mT^2 s"},
            "field_convention": (
                "H_start (CSV columns Hx, Hy) is the field in the frame of S1 at the cycle start; row k "
                "is applied on [t_k, t_{k+1}); a cycle started at heading theta applies r_theta H_start"
            ),
            "baseline": None if self.baseline is None else dict(self.baseline),
            "gaits": [g.to_dict() for g in self.gaits],
            "meta": dict(self.meta),
        }

    def save(self, folder: str | FsPath) -> FsPath:
        """Write ``folder/library.json`` and one ``NAME.csv`` per gait (each file atomically,
        library.json last); returns the folder."""
        out = FsPath(folder)
        for g in self.gaits:
            atomic_write_text(out / f"{g.name}.csv", gait_csv_text(g))
        atomic_write_text(out / LIBRARY_FILE, to_json(self.to_dict()))
        return out

    @classmethod
    def load(cls, folder: str | FsPath) -> "GaitLibrary":
        """Read a library written by :meth:`save` (CSV files with or without the first line
        FIELD_ROW_COMMENT)."""
        root = FsPath(folder)
        path = root / LIBRARY_FILE
        try:
            meta = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ValueError(f"no gait library in {str(root)!r} ({LIBRARY_FILE} missing)") from None
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: not valid JSON: {err}") from None
        params = SwimmerParams.from_dict(meta["params"])
        gaits = tuple(_gait_from_entry(root, entry, params) for entry in meta.get("gaits", []))
        return cls(params=params, hmax_mT=float(meta["hmax_mT"]), gaits=gaits, baseline=meta.get("baseline"), meta=meta.get("meta") or {})


def gait_csv_text(gait: Gait) -> str:
    """One cycle of ``gait`` from its start state as CSV text: its convention line (beginning
    with FIELD_ROW_COMMENT), then the columns of a scenario CSV (``Solution.to_csv_text``)."""
    text = gait.solution().to_csv_text()
    assert text.startswith(FIELD_ROW_COMMENT)
    return text


def read_gait_csv(path: FsPath) -> dict[str, np.ndarray]:
    """The columns of a gait CSV by name (comment lines, such as FIELD_ROW_COMMENT, skipped)."""
    try:
        lines = [ln for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip() and not ln.startswith("#")]
    except FileNotFoundError:
        raise ValueError(f"gait CSV {str(path)!r} missing") from None
    if len(lines) < 2:
        raise ValueError(f"{path}: a gait CSV needs a header line and at least one row")
    names = [c.strip() for c in lines[0].split(",")]
    data = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    if data.shape[1] != len(names):
        raise ValueError(f"{path}: {data.shape[1]} columns for the {len(names)} names of its header {names}")
    return {n: data[:, i] for i, n in enumerate(names)}


def _gait_from_entry(root: FsPath, entry: Mapping[str, Any], params: SwimmerParams) -> Gait:
    """One gait of library.json with its CSV (see :meth:`GaitLibrary.load`)."""
    cols = read_gait_csv(root / entry["file"])
    states = ["x", "y", "theta"] + [f"alpha{i + 1}" for i in range(params.n_joints)]
    missing = [c for c in ["t", *states, "Hx", "Hy"] if c not in cols]
    if missing:
        raise ValueError(f"{root / entry['file']}: columns {missing} missing")
    verification = dict(entry.get("verification") or {})
    if entry.get("D_cycle") is not None:
        verification["D_cycle"] = entry["D_cycle"]
    g = entry["g"]
    judgement = entry.get("judgement")
    return Gait(
        name=entry["name"],
        params=params,
        hmax_mT=float(entry["hmax_mT"]),
        period_s=float(entry["period_s"]),
        t_s=cols["t"],
        H_start_mT=np.column_stack([cols["Hx"], cols["Hy"]]),
        alpha_start_rad=tuple(entry["alpha_start_rad"]),
        g=(float(g["dx_um"]), float(g["dy_um"]), float(g["dtheta_rad"])),
        energy_mT2_s=float(entry["energy_mT2_s"]),
        Z=np.column_stack([cols[c] for c in states]),
        status=str(entry.get("status", "")),
        verified=bool(entry.get("verified", False)),
        verification=verification,
        problem=dict(entry.get("problem") or {}),
        stats=dict(entry.get("stats") or {}),
        judgement=None if not judgement else Verdict.from_dict(judgement),
    )


@dataclass(frozen=True)
class GaitSpec:
    """The gait problems of one library, in order (each entry a dict of the keys of a
    ``[[gait]]`` table of a specification file, see :mod:`scenarios.gaits`), for one swimmer
    under one bound, with the grid of one cycle, the sinusoid search grid (``betas_rad``,
    ``periods_s``) and an optional ``[regression]`` table. Built and validated by the
    specification loader; entries with keys relative to the reference gait or the baseline
    are resolved by :meth:`problem` as the library is built. ``multistart``: the reference
    gait (the first, from the baseline) is solved from several starts (:func:`reference_starts`)."""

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
    multistart: bool = True

    def with_overrides(self, hmax_mT: float | None = None, alpha0_rad: float | None = None) -> "GaitSpec":
        """A copy under another bound and/or rest angle α0 (the last joint's rest angle)."""
        out = self
        if hmax_mT is not None:
            if not (isinstance(hmax_mT, (int, float)) and math.isfinite(hmax_mT) and hmax_mT > 0):
                raise ValueError(f"--hmax must be a positive number of mT, got {hmax_mT!r}")
            out = replace(out, hmax_mT=float(hmax_mT))
        if alpha0_rad is not None:
            rest = list(self.params.rest_angles_rad)
            rest[-1] = alpha0_rad
            try:
                out = replace(out, params=replace(self.params, rest_angles_rad=tuple(rest)), alpha0_override=True)
            except ValueError as err:
                raise ValueError(f"--alpha0: {err}") from None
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
            raise ValueError(f"{where}: {relative} need a reference gait (the first entry), which is not available")
        if "direction_offset_rad" in entry:
            kw["direction_rad"] = reference.direction_rad + entry["direction_offset_rad"]  # type: ignore[union-attr]
        if "turn_radius_um" in entry:
            kw["turn_rad"] = reference.distance_um / entry["turn_radius_um"]  # type: ignore[union-attr]
        if entry.get("period") == "reference":
            kw["period_s"] = reference.period_s  # type: ignore[union-attr]
        if entry.get("min_speed") == "sinusoid":
            if sinusoid is None:
                raise ValueError(f"{where}: min_speed = 'sinusoid' needs the baseline")
            kw["min_speed_um_per_s"] = sinusoid.speed_um_per_s
        if "g" in kw:
            kw["g"] = tuple(kw["g"])
        if "period_bounds_s" in kw:
            kw["period_bounds_s"] = tuple(kw["period_bounds_s"])
        try:
            return GaitProblem(params=self.params, hmax_mT=self.hmax_mT, name=entry["name"], **kw)
        except ValueError as err:
            raise ValueError(f"{where}: {err}") from None


# ---- the build ---------------------------------------------------------------------------------
def comparison(gait: Gait, base: SinusoidOrbit) -> dict[str, float]:
    """Speed and energy-per-distance ratios of a gait against the baseline sinusoid."""
    return {
        "speed_ratio": gait.speed_um_per_s / base.speed_um_per_s,
        "energy_per_distance_ratio": gait.energy_per_distance_mT2_s_per_um / base.energy_per_distance_mT2_s_per_um,
    }


def baseline(spec: GaitSpec, log: Callable[[str], None] | None = None) -> tuple[SinusoidOrbit, dict[str, Any]]:
    """The best sinusoid under the spec's bound (the small search of :mod:`ocp.gait.sinusoid`)."""
    model = build_model(spec.params)
    tau = spec.params.scales.time_s
    betas = spec.sinusoid.get("betas_rad", SEARCH_BETAS_RAD)
    periods = [p / tau for p in spec.sinusoid["periods_s"]] if "periods_s" in spec.sinusoid else SEARCH_PERIODS_TAU
    search = best_sinusoid(model, spec.hmax_mT, betas, periods, progress=log)
    return search.best, search.to_dict()


def reference_starts(spec: GaitSpec, base: SinusoidOrbit, n: int) -> list[CycleGuess]:
    """Starts of the reference gait: the best sinusoid's orbit projected on the grid, and the
    steady orbits of square waves (|H| = Hmax, flipping between (Bx, ±By)) around it, which
    have the bang-bang character of the optimal strokes (see :mod:`ocp.gait.solver`)."""
    model = build_model(spec.params)
    starts = [CycleGuess.from_sinusoid(base, n, spec.params)]
    for dbeta, factor in SQUARE_STARTS:
        beta = min(base.beta_rad + dbeta, math.pi / 2)
        o = steady_orbit(model, spec.hmax_mT, beta, base.period_s * factor, waveform="square")
        starts.append(CycleGuess.from_sinusoid(o, n, spec.params))
    return starts


def _entry_line(g: Gait, base: SinusoidOrbit, seconds: float) -> str:
    """One line of the build's log for a finished gait."""
    rest = (g.verification or {}).get("from_rest") or {}
    return (
        f"  {g.name:12s} {('verified' if g.verified else 'REJECTED'):9s} {g.status:16s} {g.stats.get('iterations', -1):4d} it  "
        f"{g.speed_um_per_s:9.4g} um/s ({g.speed_um_per_s / base.speed_um_per_s:5.2f}x sinusoid)  "
        f"dir {g.direction_rad:+.3f} turn {g.turn_rad:+.4f} rad  P {g.period_s:.3g} s  "
        f"transient {rest.get('transient_cycles', '-')} cycles  {seconds:.1f} s"
        + ("" if g.verified else f"  [{g.verdict}]")
    )


def solve_entries(
    spec: GaitSpec,
    base: SinusoidOrbit,
    names: list[str] | None = None,
    solver: GaitSolver | None = None,
    verify: bool = True,
    log: Callable[[str], None] | None = print,
    multistart: bool = True,
    results: list[Gait] | None = None,
    on_step: Callable[[str], None] | None = None,
) -> list[Gait]:
    """Solve the spec's gaits in order (only ``names`` if given), each from its ``init``
    (default the previous one solved; the first from the baseline); returns every result,
    verified or not, each appended to ``results`` (if given) as soon as it is finished. An
    init that was not solved falls back to the previous gait solved. The reference (first)
    gait, when it starts from the baseline and ``multistart`` is on, is solved from several
    starts (:func:`reference_starts`) and the best verified kept. ``log`` gets one line per
    gait and the progress (gaits done / total, time left); ``on_step`` is told the step
    before each gait ("gait NAME"). Runs in a stop guard: a stop request raises StopRequested
    between two CasADi calls and the gait in progress is dropped."""
    say = log if log is not None else (lambda _s: None)
    gs = solver or GaitSolver(spec.params, spec.hmax_mT, spec.grid, log=log)
    out: list[Gait] = results if results is not None else []
    done: dict[str, Gait] = {g.name: g for g in out}
    reference: Gait | None = out[0] if out else None
    previous: Gait | None = next((g for g in reversed(out) if g.stats.get("success")), None)
    todo = [e for e in spec.entries if (names is None or e["name"] in names) and e["name"] not in done]
    progress = Progress(f"[{spec.library_name}] gaits", len(todo) + len(done), log, unit="done")
    with stop_on_signals():
        for entry in todo:
            (on_step or check_stop)(f"gait {entry['name']}")
            say(f"  {entry['name']}: solving ...")
            problem = spec.problem(entry, reference, base)
            init, init_label = _initial(spec, entry, gs, base, done, previous, multistart and reference is None)
            t0, c0 = time.perf_counter(), time.process_time()
            g = gs.solve(problem, init, verify=verify)
            g = replace(g, stats={**dict(g.stats), "init": init_label, "entry_wall_s": time.perf_counter() - t0,
                                  "entry_cpu_s": time.process_time() - c0})
            out.append(g)
            done[g.name] = g
            previous = g if g.stats.get("success") else previous
            reference = reference or g
            say(_entry_line(g, base, time.perf_counter() - t0))
            progress.tick(len(out), force=True)
    return out


def _initial(spec: GaitSpec, entry: Mapping[str, Any], gs: GaitSolver, base: SinusoidOrbit, done: Mapping[str, Gait],
             previous: Gait | None, several: bool) -> tuple[Gait | CycleGuess | list[CycleGuess], str]:
    """The start of one entry and its label: its ``init`` gait (the previous one solved by
    default), or the sinusoid (the first entry, or ``init = "sinusoid"``), from several starts
    when ``several``."""
    init_name = entry.get("init")
    if init_name == "sinusoid" or previous is None:
        if several:
            starts = reference_starts(spec, base, gs.grid.N)
            return starts, f"sinusoid and {len(starts) - 1} square waves"
        return CycleGuess.from_sinusoid(base, gs.grid.N, spec.params), "sinusoid"
    start = done.get(init_name, previous) if init_name else previous
    return start, start.name


def library_meta(spec: GaitSpec, base: SinusoidOrbit, search: Mapping[str, Any], gaits: list[Gait], rejected: list[Gait],
                 t_total: float, status: str) -> dict[str, Any]:
    """The meta block of library.json: the specification, the grid, the comparisons with the
    baseline, the rejected gaits with the reason, the sinusoid search, time and status."""
    return {
        "specification": spec.name,
        "source": spec.source,
        "description": spec.description,
        "grid": {f.name: getattr(spec.grid, f.name) for f in fields(Grid)},
        "verification_cycles": VERIFY_CYCLES,
        "comparison": {g.name: comparison(g, base) for g in gaits},
        "rejected": [{**g.summary(), "status": g.status, "reason": (g.verification or {}).get("reason") or g.stats.get("hint", ""),
                      "verdict": g.verdict, "state": "" if g.judgement is None else g.judgement.state,
                      "comparison": comparison(g, base), "file": f"rejected/{g.name}.csv" if g.Z is not None else None}
                     for g in rejected],
        "sinusoid_search": list(search.get("search", [])),
        "build_wall_s": t_total,
        "status": status,
    }


@dataclass
class LibraryBuild:
    """One library build (see :func:`build_library`): what exists so far.

    Attributes:
        spec: what is built.
        base, search: the baseline and its search (None and empty until found).
        results: every gait finished, verified or not, in the order solved.
        finished: every gait problem was solved.
        t0: when the build started (perf_counter, s).
    """

    spec: GaitSpec
    base: SinusoidOrbit | None = None
    search: dict[str, Any] = field(default_factory=lambda: {"search": []})
    results: list[Gait] = field(default_factory=list)
    finished: bool = False
    t0: float = field(default_factory=time.perf_counter)

    @property
    def verified(self) -> list[Gait]:
        """The verified gaits (the library's)."""
        return [g for g in self.results if g.verified]

    @property
    def rejected(self) -> list[Gait]:
        """The gaits solved but not verified, or not solved, each with its verdict."""
        return [g for g in self.results if not g.verified]

    def run(self, log: Callable[[str], None] | None = None, on_step: Callable[[str], None] | None = None) -> "LibraryBuild":
        """The baseline, then every gait problem in order (``on_step`` is told each step, see
        :func:`solve_entries`); a stop request raises StopRequested and leaves what was
        finished in place."""
        say = log if log is not None else (lambda _s: None)
        spec = self.spec
        with stop_on_signals():
            if self.base is None:
                (on_step or check_stop)("the sinusoid baseline")
                say(f"[{spec.library_name}] best sinusoid under |H| <= {spec.hmax_mT:g} mT ...")
                self.base, self.search = baseline(spec, log=log)
                b = self.base
                say(f"  sinusoid  beta {b.beta_rad:.3f} rad, P {b.period_s:.3g} s: {b.speed_um_per_s:.4g} um/s, "
                    f"{b.energy_per_distance_mT2_s_per_um:.4g} mT^2 s/um, transient {b.transient_cycles} cycles from rest")
            say(f"[{spec.library_name}] {len(spec.entries)} gaits on N = {spec.grid.N} intervals per cycle ...")
            solve_entries(spec, self.base, log=log, multistart=spec.multistart, results=self.results, on_step=on_step)
        self.finished = True
        return self

    def library(self) -> GaitLibrary:
        """The library of the verified gaits so far, with its meta (status "completed" once
        finished, "interrupted" before); ValueError before the baseline exists."""
        if self.base is None:
            raise ValueError(f"[{self.spec.library_name}] no library yet: the baseline was not found")
        status = COMPLETED if self.finished else INTERRUPTED
        meta = library_meta(self.spec, self.base, self.search, self.verified, self.rejected, time.perf_counter() - self.t0, status)
        return GaitLibrary(params=self.spec.params, hmax_mT=self.spec.hmax_mT, gaits=tuple(self.verified),
                           baseline=self.base.to_dict(), meta=meta)


def build_library(spec: GaitSpec, log: Callable[[str], None] | None = None) -> LibraryBuild:
    """Build the library of ``spec`` (the sinusoid baseline, every gait solved and verified);
    the finished :class:`LibraryBuild` (``.library()``, ``.rejected``). Writes no file."""
    return LibraryBuild(spec).run(log)


__all__ = [
    "COMPLETED",
    "FIELD_ROW_COMMENT",
    "GaitLibrary",
    "GaitSpec",
    "INTERRUPTED",
    "LIBRARY_FILE",
    "LibraryBuild",
    "baseline",
    "build_library",
    "comparison",
    "gait_csv_text",
    "library_meta",
    "read_gait_csv",
    "reference_starts",
    "solve_entries",
]
