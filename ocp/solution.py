"""The Solution record shared by every method (explicit tracking, collocation, linear, …).

Physical units throughout (s, μm, rad, mT). A Solution holds the time grid, the states
at its times, the body-frame field (row k applied on [t_k, t_{k+1}) for piecewise
constant fields, the sampled value for continuous ones), the reference path and horizon
of its problem, figures of merit, solver statistics and the verdict of its
re-simulation (:mod:`ocp.verdict`). It saves itself as ``STEM.csv`` (the trajectory,
columns ``t,x,y,theta,alpha1,…,H_par,H_perp,Hx,Hy``) and ``STEM.json`` (everything
else), with its re-simulated trajectory, when it has one, beside it as
``STEM_resim.csv``/``.json``; each file is written atomically, and it loads back.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from models.params import SwimmerParams
from ocp.files import atomic_write_text, jsonable, to_json
from ocp.paths import Path, path_from_dict
from ocp.verdict import Verdict

SOLUTION_FORMAT_VERSION: int = 3
"""Version 2 adds the path, the horizon, the verdict and the re-simulation; version 3 the
verdict's whole record ("judgement", :class:`ocp.verdict.Verdict`), the field frame and the
CSV's convention line. Older files still load: without what they lack."""
RESIM_SUFFIX: str = "_resim"
"""Stem suffix of the re-simulated trajectory's files."""
FIELD_FRAMES: tuple[str, ...] = ("body", "lab")
"""Which field columns a trajectory's rows hold as the applied field: "body" (H_par, H_perp in
S1's frame: what a collocation plan applies) or "lab" (Hx, Hy: what coils apply; the long
moves and the gaits, whose field is fixed in the lab, or the start frame, over each row)."""
CSV_CONVENTION_PREFIX: str = "# field "
"""The first line of every trajectory CSV states its convention, e.g.
``# field held per row: H_par,H_perp (S1 frame)``; readers skip lines starting with "#"."""
STATS_IN_SUMMARY: tuple[str, ...] = (
    "iterations",
    "objective",
    "wall_time_s",
    "return_status",
    "hint",
    "init",
    "init_requested",
    "attempts",
    "resim_error_um",
    "resim_error_ell",
    "resim_error_t_s",
    "resim_path_distance_um",
    "resim_end_miss_um",
    "resim_tol_um",
    "resim_status",
    "resim_propagator_error_um",
    "open_loop_growth",
    "open_loop_growth_from_s",
    "open_loop_growth_to_s",
    "open_loop_tenfold_time_s",
    "open_loop_warning",
)
"""Statistics copied into :meth:`Solution.summary` (None where a method has none)."""


@dataclass(kw_only=True)
class Solution:
    """A trajectory with its fields, from any method (construct with keywords).

    Attributes:
        method: "explicit", "ocp", "linear", "resim", …
        params: the swimmer.
        t: times (s), shape (K,).
        Z: states (K, n+2): x, y in μm, angles in rad.
        H: body-frame field (K, 2) in mT: (H∥, H⊥).
        D: D(α) along Z, nondimensional (units D₀), shape (K,).
        status: "completed", "Solve_Succeeded", an event name, "interrupted", …
        success: whether the method reached what it was asked (decided by the method).
        control: "piecewise_constant" or "continuous" (how to read H between times).
        p_ref: reference positions (K, 2) in μm, or None.
        path: the problem's reference path, or None (point-to-point, linear steering).
        T_s: the problem's horizon (s), or None (then the last time is the horizon).
        energy_mT2_s: ∫|H|² dt in mT²·s.
        verified: the fields, re-simulated, do what the Solution claims (ocp.verdict).
        verdict: "verified", "unverified: …", "solver failed: …", or "" (not judged).
        resim: the re-simulated trajectory (a Solution, method "resim"), or None.
        judgement: the verdict's whole record (:class:`ocp.verdict.Verdict`, the same for
            every kind of result), or None when not judged.
        stats: solver statistics and figures of merit (JSON-serialisable).
        multipliers: a collocation solve's constraint multipliers as densities in time
            (:mod:`ocp.warmstart`), for a primal-dual warm start on another grid; None
            otherwise. Not written to the files.
        field_frame: which columns hold the applied field (FIELD_FRAMES): "body" (the
            default, H is what was applied) or "lab" (the lab-frame field r_θ(t_k) H_k of each
            row is what was applied and held; H is then its body-frame value at t_k).
        collocation: optional collocation data to sample between grid points:
            {"tau": (d+1,) local points in [0, 1] starting with 0,
             "Xc": (Ne, d+1, n+2) nondimensional states at those points of each of the
             Ne = len(t) − 1 collocation elements (the element's start first),
             "scheme": the collocation scheme}.
    """

    method: str
    params: SwimmerParams
    t: np.ndarray
    Z: np.ndarray
    H: np.ndarray
    D: np.ndarray
    status: str
    success: bool
    control: str = "piecewise_constant"
    p_ref: np.ndarray | None = None
    path: Path | None = None
    T_s: float | None = None
    energy_mT2_s: float = float("nan")
    verified: bool = False
    verdict: str = ""
    resim: "Solution | None" = None
    judgement: Verdict | None = field(default=None, repr=False, compare=False)
    stats: dict[str, Any] = field(default_factory=dict)
    field_frame: str = "body"
    collocation: dict[str, Any] | None = None
    multipliers: dict[str, Any] | None = field(default=None, repr=False, compare=False)

    # ---- derived quantities -------------------------------------------------------
    @property
    def horizon_s(self) -> float:
        """The problem's horizon T_s (s), or the last time when it has none."""
        if self.T_s is not None:
            return float(self.T_s)
        return float(self.t[-1]) if len(self.t) else float("nan")

    @property
    def H_lab(self) -> np.ndarray:
        """(Hx, Hy) in mT: the body-frame field rotated by θ(t_k)."""
        th = self.Z[:, 2]
        c, s = np.cos(th), np.sin(th)
        return np.column_stack([c * self.H[:, 0] - s * self.H[:, 1], s * self.H[:, 0] + c * self.H[:, 1]])

    @property
    def max_field_mT(self) -> float:
        """max_k |H_k| in mT (over rows that are applied)."""
        rows = self.H[:-1] if self.control == "piecewise_constant" and len(self.H) > 1 else self.H
        return float(np.nanmax(np.linalg.norm(rows, axis=1))) if len(rows) else float("nan")

    @property
    def tracking_error_um(self) -> np.ndarray:
        """|p − p_ref| at each time (μm); NaN when there is no reference."""
        if self.p_ref is None:
            return np.full(self.t.shape, np.nan)
        return np.linalg.norm(self.Z[:, :2] - self.p_ref, axis=1)

    @property
    def max_tracking_error_um(self) -> float:
        """max |p − p_ref| (μm)."""
        e = self.tracking_error_um
        return float(np.nanmax(e)) if np.any(np.isfinite(e)) else float("nan")

    @property
    def min_D(self) -> float:
        """min D along the trajectory (units D₀)."""
        return float(np.nanmin(self.D)) if np.any(np.isfinite(self.D)) else float("nan")

    def summary(self) -> dict[str, Any]:
        """Figures of merit, JSON-ready (the per-method entries of results/NAME/summary.json)."""
        out: dict[str, Any] = {
            "method": self.method,
            "status": self.status,
            "success": bool(self.success),
            "verified": bool(self.verified),
            "verdict": self.verdict,
            "control": self.control,
            "energy_mT2_s": self.energy_mT2_s,
            "max_field_mT": self.max_field_mT,
            "max_tracking_error_um": self.max_tracking_error_um,
            "min_D": self.min_D,
            "t_end_s": float(self.t[-1]) if len(self.t) else float("nan"),
        }
        out.update({key: self.stats.get(key) for key in STATS_IN_SUMMARY})
        return jsonable(out)

    # ---- sampling -----------------------------------------------------------------
    def sample(self, t_s: np.ndarray) -> np.ndarray:
        """States at arbitrary times (s): the collocation polynomial when available,
        else linear interpolation between grid times."""
        tq = np.atleast_1d(np.asarray(t_s, dtype=float))
        if self.collocation is None:
            return np.column_stack([np.interp(tq, self.t, self.Z[:, i]) for i in range(self.Z.shape[1])])
        tau = np.asarray(self.collocation["tau"], dtype=float)
        Xc = np.asarray(self.collocation["Xc"], dtype=float)
        grid = self.t
        N = Xc.shape[0]
        k = np.clip(np.searchsorted(grid, tq, side="right") - 1, 0, N - 1)
        h = grid[k + 1] - grid[k]
        s = (tq - grid[k]) / h
        # Lagrange basis on tau
        L = np.ones((tq.size, tau.size))
        for j in range(tau.size):
            for r in range(tau.size):
                if r != j:
                    L[:, j] *= (s - tau[r]) / (tau[j] - tau[r])
        Xnd = np.einsum("qj,qjn->qn", L, Xc[k])
        Xnd[:, :2] *= self.params.scales.length_um
        return Xnd

    # ---- files --------------------------------------------------------------------
    def columns(self) -> list[str]:
        """CSV column names."""
        alphas = [f"alpha{j + 1}" for j in range(self.params.n_joints)]
        return ["t", "x", "y", "theta", *alphas, "H_par", "H_perp", "Hx", "Hy"]

    def csv_convention(self) -> str:
        """The first line of the CSV: which field columns were applied, held or interpolated."""
        cols, frame = ("H_par,H_perp", "S1 frame") if self.field_frame == "body" else ("Hx,Hy", "lab frame")
        how = "held per row" if self.control == "piecewise_constant" else "sampled per row, linear in between"
        return f"{CSV_CONVENTION_PREFIX}{how}: {cols} ({frame}); t s, x y um, angles rad, fields mT"

    def to_csv_text(self) -> str:
        """The trajectory as CSV text (t s, x y μm, angles rad, fields mT), its first line the
        convention (:meth:`csv_convention`)."""
        data = np.column_stack([self.t, self.Z, self.H, self.H_lab])
        lines = [self.csv_convention(), ",".join(self.columns())]
        lines += [",".join(f"{v:.12g}" for v in row) for row in data]
        return "\n".join(lines) + "\n"

    def to_dict(self, resim_stem: str | None = None) -> dict[str, Any]:
        """Everything but the CSV columns (``resim_stem``: the re-simulation's file stem)."""
        return {
            "format_version": SOLUTION_FORMAT_VERSION,
            "method": self.method,
            "params": self.params.to_dict(),
            "status": self.status,
            "success": self.success,
            "verified": self.verified,
            "verdict": self.verdict,
            "control": self.control,
            "path": None if self.path is None else self.path.to_dict(),
            "T_s": self.T_s,
            "energy_mT2_s": self.energy_mT2_s,
            "summary": self.summary(),
            "stats": self.stats,
            "D": self.D,
            "p_ref_um": None if self.p_ref is None else self.p_ref,
            "collocation": self.collocation,
            "field_frame": self.field_frame,
            "resim": resim_stem,
            "judgement": None if self.judgement is None else self.judgement.to_dict(),
        }

    def save(self, stem: str | os.PathLike) -> tuple[FsPath, FsPath]:
        """Write ``STEM.csv`` and ``STEM.json`` atomically (and, with a re-simulation,
        ``STEM_resim.csv``/``.json`` first); returns the paths of the first two."""
        stem = FsPath(stem)
        csv_path, json_path = stem.with_suffix(".csv"), stem.with_suffix(".json")
        resim_stem = None
        if self.resim is not None:
            resim_stem = stem.name + RESIM_SUFFIX
            self.resim.save(stem.with_name(resim_stem))
        csv_text, json_text = self.to_csv_text(), to_json(self.to_dict(resim_stem))
        atomic_write_text(csv_path, csv_text)
        atomic_write_text(json_path, json_text)
        return csv_path, json_path

    @classmethod
    def load(cls, stem: str | os.PathLike) -> "Solution":
        """Read a Solution written by :meth:`save` (with its re-simulation, if saved)."""
        stem = FsPath(stem)
        meta = json.loads(stem.with_suffix(".json").read_text(encoding="utf-8"))
        params = SwimmerParams.from_dict(meta["params"])
        nj = params.n_joints
        _, _, data = read_csv_table(stem.with_suffix(".csv"))
        t, Z, H = data[:, 0], data[:, 1 : 4 + nj], data[:, 4 + nj : 6 + nj]
        p_ref = None if meta.get("p_ref_um") is None else np.asarray(meta["p_ref_um"], dtype=float)
        D = np.asarray([np.nan if d is None else d for d in meta["D"]], dtype=float)
        energy = meta.get("energy_mT2_s")
        path = None if meta.get("path") is None else path_from_dict(meta["path"])
        resim = None if not meta.get("resim") else cls.load(stem.with_name(meta["resim"]))
        judgement = None if not meta.get("judgement") else Verdict.from_dict(meta["judgement"])
        return cls(
            method=meta["method"],
            params=params,
            t=t,
            Z=Z,
            H=H,
            D=D,
            status=meta["status"],
            success=bool(meta["success"]),
            control=meta.get("control", "piecewise_constant"),
            p_ref=p_ref,
            path=path,
            T_s=meta.get("T_s"),
            energy_mT2_s=float("nan") if energy is None else float(energy),
            verified=bool(meta.get("verified", False)),
            verdict=str(meta.get("verdict", "")),
            resim=resim,
            judgement=None if judgement is None else replace(judgement, resim=resim),
            stats=meta.get("stats", {}),
            field_frame=str(meta.get("field_frame", "body")),
            collocation=meta.get("collocation"),
        )

    # ---- figures ------------------------------------------------------------------
    def plot(self, kind: str = "snapshots", **kwargs: Any) -> Any:
        """A matplotlib figure: "snapshots" (swimmer along the path) or "timeseries"
        (states, H∥/H⊥ and Hx/Hy against time). Returns the Figure; never shows."""
        from ocp import plots

        if kind == "snapshots":
            return plots.snapshots(self, **kwargs)
        if kind == "timeseries":
            return plots.timeseries(self, **kwargs)
        raise ValueError(f"unknown plot kind {kind!r}; use 'snapshots' or 'timeseries'")


def read_csv_table(path: str | os.PathLike) -> tuple[str, list[str], np.ndarray]:
    """A trajectory CSV of the product (or one written the same way): its convention line
    ("" when the file has none: files written before it was added), its column names and
    its rows (n_rows, n_columns). ValueError naming the file when it is not such a table."""
    p = FsPath(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{p}: cannot be read as a CSV table ({err})") from None
    convention = next((ln for ln in lines if ln.startswith(CSV_CONVENTION_PREFIX)), "")
    body = [ln for ln in lines if ln.strip() and not ln.startswith("#")]
    if len(body) < 2:
        raise ValueError(f"{p}: needs a header line and at least one row, got {len(body)} lines")
    names = [c.strip() for c in body[0].split(",")]
    try:
        data = np.array([[float(v) for v in ln.split(",")] for ln in body[1:]], dtype=float)
    except ValueError as err:
        raise ValueError(f"{p}: a row is not numbers ({err})") from None
    if data.ndim != 2 or data.shape[1] != len(names):
        raise ValueError(f"{p}: rows must have the {len(names)} columns of the header")
    return convention, names, data


def D_along(model: Any, Z_phys: np.ndarray) -> np.ndarray:
    """D(α) (units D₀) at each row of a physical state array, via the model's Function."""
    alpha = np.asarray(Z_phys, dtype=float)[:, 3:]
    f = model.D.map(alpha.shape[0])
    return np.array(f(alpha.T)).ravel()
