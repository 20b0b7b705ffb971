"""Replay any saved trajectory: its field re-simulated from its first row, against its rows.

Every trajectory CSV the product writes (a plan ``ocp.csv``, ``explicit.csv``, a
re-simulation ``*_resim.csv``, ``longrange.csv``, a gait's cycle, an execution plan) has the
columns ``t, x, y, theta, alpha1 … , H_par, H_perp, Hx, Hy`` (s, μm, rad, mT) and states in its
first line which field columns were applied and how (:meth:`ocp.solution.Solution.csv_convention`):

* ``held per row: H_par,H_perp (S1 frame)``: row k's body-frame field on [t_k, t_{k+1});
* ``held per row: Hx,Hy (lab frame)``: row k's lab-frame field on [t_k, t_{k+1});
* ``sampled per row, linear in between``: the field interpolated linearly between rows.

Files written before that line existed are read by their sibling JSON (its method, control
and field frame) or, without one, as held body-frame rows. :func:`replay_csv` re-simulates
the file's field from its first state with the product's one re-simulation entry point
(:func:`ocp.verdict.resimulate_fields`) and reports the largest deviation of the tracked
point from the file's rows: within the tolerance the file says what its field does; beyond
it, it does not (the right answer for an open-loop unstable plan too: its own field does not
keep it on its rows).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from models.params import SwimmerParams
from models.swimmer import build_model
from ocp.solution import read_csv_table
from ocp.verdict import DEFAULT_TOL_ELL, RESIM_PROPAGATOR, resimulate_fields

LAB_METHODS: frozenset[str] = frozenset({"longrange", "gait"})
"""Methods whose files, written before the convention line, hold the lab-frame field."""


@dataclass(frozen=True)
class Replay:
    """What a replay found (μm, s).

    Attributes:
        path: the CSV replayed.
        convention: how its field was read ("held body", "held lab", "linear body", "linear lab")
            and where that came from.
        rows: rows replayed.
        max_deviation_um, t_max_s: largest distance of the re-simulated tracked point from the
            file's rows, and where.
        max_state_deviation: largest deviation of any state (nondimensional: ℓ and rad).
        tol_um: the tolerance.
        within: max_deviation_um ≤ tol_um and the integration completed.
        status: the integrator's status.
        propagator: what re-simulated.
    """

    path: str
    convention: str
    rows: int
    max_deviation_um: float
    t_max_s: float
    max_state_deviation: float
    tol_um: float
    within: bool
    status: str
    propagator: str

    def line(self) -> str:
        """One line for the command line."""
        verdict = "within" if self.within else "beyond"
        return (f"{self.path}: {self.rows} rows replayed ({self.convention}); the re-simulated tracked point "
                f"deviates by at most {self.max_deviation_um:.3g} um (at t = {self.t_max_s:.4g} s), {verdict} the "
                f"tolerance {self.tol_um:.3g} um [{self.status}, {self.propagator}]")


def _read_json(path: FsPath) -> dict[str, Any]:
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: not a readable JSON file ({err})") from None
    return meta if isinstance(meta, dict) else {}


def _params_from(csv: FsPath, params_json: str | FsPath | None) -> tuple[SwimmerParams, dict[str, Any]]:
    """The swimmer of a CSV: ``params_json`` (a summary.json or a Solution's .json with a
    "params" block), else the CSV's sibling .json, else the folder's summary.json (or a
    gait library.json); and what says how its field is held when the file does not: the
    sibling JSON (its method, control, frame; {"method": "gait"} for a gait library's file)."""
    sibling = csv.with_suffix(".json")
    own: dict[str, Any] = _read_json(sibling) if sibling.is_file() else {}
    if not own and (csv.parent / "library.json").is_file():
        own = {"method": "gait", "source": "library.json"}
    candidates = [FsPath(params_json)] if params_json is not None else [sibling, csv.parent / "summary.json",
                                                                         csv.parent / "library.json"]
    for c in candidates:
        if c.is_file():
            meta = _read_json(c)
            if isinstance(meta.get("params"), dict):
                return SwimmerParams.from_dict(meta["params"]), own
    where = str(params_json) if params_json is not None else f"{sibling.name}, summary.json or library.json beside it"
    raise ValueError(f"{csv}: no swimmer parameters found in {where}; give --params FILE.json (a summary.json)")


def _convention(line: str, meta: dict[str, Any]) -> tuple[str, str, str]:
    """(frame, kind, where it came from) of a file: its convention line, else its JSON."""
    if line:
        frame = "lab" if "(lab frame)" in line else "body"
        kind = "pwl" if "linear in between" in line else "pwc"
        return frame, kind, "its first line"
    method = str(meta.get("method", ""))
    frame = str(meta.get("field_frame", "lab" if method in LAB_METHODS else "body"))
    kind = "pwl" if meta.get("control") == "continuous" else "pwc"
    return frame, kind, str(meta.get("source", "its JSON")) if meta else "an assumption: no convention line, no JSON"


def replay_csv(path: str | FsPath, params_json: str | FsPath | None = None, tol_um: float | None = None) -> Replay:
    """Replay the trajectory CSV ``path`` (see the module doc); ValueError on a bad file."""
    csv = FsPath(path)
    line, names, data = read_csv_table(csv)
    params, meta = _params_from(csv, params_json)
    nz = params.n_states
    needed = ["t", "x", "y", "theta", *[f"alpha{j + 1}" for j in range(params.n_joints)], "H_par", "H_perp", "Hx", "Hy"]
    missing = [c for c in needed if c not in names]
    if missing:
        raise ValueError(f"{csv}: missing columns {missing} for a {params.n_links}-link swimmer (have {names})")
    col = {c: names.index(c) for c in needed}
    t = data[:, col["t"]]
    Z = data[:, [col[c] for c in needed[1 : 1 + nz]]]
    frame, kind, source = _convention(line, meta)
    H = data[:, [col["H_par"], col["H_perp"]]] if frame == "body" else data[:, [col["Hx"], col["Hy"]]]
    keep = np.concatenate([[True], np.diff(t) > 0])  # repeated times (an element's end and the next start)
    t, Z, H = t[keep], Z[keep], H[keep]
    tol = DEFAULT_TOL_ELL * params.length_um if tol_um is None else float(tol_um)
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"tolerance must be a positive number of um, got {tol_um!r}")
    res = resimulate_fields(build_model(params), Z[0], t, H, frame=frame, kind=kind)
    ok = np.all(np.isfinite(res.Z), axis=1)
    dev = np.full(t.size, math.inf)
    dev[ok] = np.linalg.norm(res.Z[ok, :2] - Z[ok, :2], axis=1)
    k = int(np.argmax(dev))
    state = np.abs(res.Z[ok] - Z[ok])
    state[:, :2] /= params.length_um
    label = f"{'held' if kind == 'pwc' else 'linear'} {frame}, from {source}"
    return Replay(str(csv), label, int(t.size), float(dev[k]), float(t[k]), float(np.max(state)) if state.size else math.inf,
                  tol, bool(res.success and dev[k] <= tol), res.status, RESIM_PROPAGATOR)


__all__ = ["Replay", "replay_csv"]
