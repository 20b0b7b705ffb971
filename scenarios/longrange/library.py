"""The gait library of a long-range scenario, its stroke family and the strokes at hand.

``[longrange] library = "NAME"`` names the libraries ``python -m scenarios gaits NAME --hmax H``
builds: ``OUT/gaits/NAME_<H>mT`` (``NAME_<H>mT_alpha0_<x>rad`` when built with ``--alpha0``),
looked up under OUT/gaits/ and then the repository's results/gaits/, for the scenario's bound
and swimmer; a folder path names one library. Every message names the folder and the command
that builds what is missing:

* no library for the bound: the speed the path needs, the fastest verified straight stroke
  under the bound among the libraries of NAME at hand, the T or Hmax that would do and the
  command (:func:`ocp.longrange.feasibility.speed_infeasible`);
* a library for another swimmer (another α0, another number of links): which, and the
  command that builds one for the scenario's swimmer;
* a library whose gaits cannot make a family (none verified, none turning both ways).

The stroke family of a library is read from a ``family.json`` of the same library (same
digest) in OUT/*/ or results/*/ when there is one, else fitted (tens of seconds).
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import replace
from pathlib import Path as FsPath
from typing import Any

from models.params import SwimmerParams
from models.swimmer import SwimmerModel
from ocp.longrange import GaitFamily, Stroke, fit_family, straight_strokes
from ocp.longrange.family import FAMILY_FORMAT_VERSION, family_gaits, library_digest
from ocp.longrange.feasibility import Build, speed_infeasible
from scenarios.locations import REPO_RESULTS
from scenarios.longrange.spec import LongRangeScenario

LIBRARY_FILE: str = "library.json"
"""The file that makes a folder a gait library (ocp.gait.GaitLibrary.save)."""
GAITS_DIR: str = "gaits"
"""The libraries' folder under a results folder."""
LIBRARY_NAME = re.compile(r"^(?P<spec>.+?)_(?P<hmax>[0-9.eE+-]+)mT(?:_alpha0_(?P<alpha0>[0-9.eE+-]+)rad)?$")
"""The folder name ``python -m scenarios gaits`` gives a library (scenarios.gaits.GaitSpec.library_name)."""


def repo_results() -> FsPath:
    """The repository's results/ folder (committed gait libraries and stroke families)."""
    return REPO_RESULTS


def library_tag(spec: str, hmax_mT: float, alpha0_rad: float | None = None) -> str:
    """``SPEC_<H>mT``, or ``SPEC_<H>mT_alpha0_<x>rad`` for a library built with ``--alpha0``."""
    tag = f"{spec}_{hmax_mT:g}mT"
    return tag if alpha0_rad is None else f"{tag}_alpha0_{alpha0_rad:.4g}rad"


def _roots(out_root: FsPath) -> list[FsPath]:
    roots = [FsPath(out_root) / GAITS_DIR, repo_results() / GAITS_DIR]
    return roots if roots[0].resolve() != roots[1].resolve() else roots[:1]


def _params_of(folder: FsPath) -> SwimmerParams | None:
    """The swimmer of the library in ``folder`` (None when it has no readable library.json)."""
    try:
        return SwimmerParams.from_dict(json.loads((folder / LIBRARY_FILE).read_text(encoding="utf-8"))["params"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def spec_of(lsc: LongRangeScenario) -> str:
    """The gait specification the scenario's library comes from (its name, or the name in
    the folder's name)."""
    if not _is_path(lsc.library):
        return lsc.library
    m = LIBRARY_NAME.match(FsPath(lsc.library).name)
    return m.group("spec") if m else FsPath(lsc.library).name


def _spec_params(spec: str) -> SwimmerParams:
    """The swimmer of the gait specification ``spec`` (the Table swimmer when it is not a
    built-in specification)."""
    from scenarios.gaits import load_spec

    try:
        return load_spec(spec).params
    except ValueError:
        return SwimmerParams.paper()


def _alpha0_apart(ref: SwimmerParams, params: SwimmerParams) -> bool:
    """``params`` is ``ref`` but for the rest angles (what ``--alpha0`` changes)."""
    if len(ref.rest_angles_rad) != len(params.rest_angles_rad) or ref.rest_angles_rad[:-1] != params.rest_angles_rad[:-1]:
        return False  # another number of joints, or another rest angle than the last one's
    return replace(ref, rest_angles_rad=params.rest_angles_rad) == params


def build_command(lsc: LongRangeScenario) -> Build:
    """The command that builds a library of the scenario's specification for a bound (mT),
    for the scenario's swimmer: with ``--alpha0`` when only the rest angle differs from the
    specification's swimmer, from a specification file of the scenario's swimmer otherwise."""
    spec, params = spec_of(lsc), lsc.base.params
    ref = _spec_params(spec)
    if not _alpha0_apart(ref, params):
        return lambda h: (f"python -m scenarios gaits SPEC.toml --hmax {h:g}, SPEC.toml being scenarios/data/gaits/{spec}.toml "
                          "with the scenario's [swimmer] table")
    extra = "" if ref == params else f" --alpha0 {params.rest_angles_rad[-1]!r}"
    return lambda h: f"python -m scenarios gaits {spec} --hmax {h:g}{extra}"


def _is_path(library: str) -> bool:
    return "/" in library or os.sep in library


def _swimmer(params: SwimmerParams) -> str:
    return f"{params.n_links} links, alpha0 = {params.rest_angles_rad[-1]:.6g} rad"


def available_strokes(lsc: LongRangeScenario, out_root: FsPath) -> list[Stroke]:
    """The verified straight strokes of every library of the scenario's specification for
    its swimmer at hand (OUT/gaits/ first, then results/gaits/; one library per name)."""
    from ocp.gait import GaitLibrary  # the gait module's library format

    spec, seen, out = spec_of(lsc), set(), []
    folders = [FsPath(lsc.library)] if _is_path(lsc.library) else []
    for root in _roots(out_root):
        folders += sorted(root.glob(f"{spec}_*mT*")) if root.is_dir() else []
    for folder in folders:
        if folder.name in seen or _params_of(folder) != lsc.base.params:
            continue
        seen.add(folder.name)
        try:
            out += straight_strokes(GaitLibrary.load(folder), folder.name)
        except (OSError, ValueError, KeyError):
            continue
    return out


def library_folder(lsc: LongRangeScenario, out_root: FsPath) -> FsPath:
    """Where the scenario's gait library is (see the module doc); LongRangeInfeasible when no
    library exists for its bound, ValueError for a library of another swimmer or a folder
    without a library, each naming the folder and the command that builds one."""
    hmax = lsc.settings.hmax_mT
    build = build_command(lsc)
    how = f"`{build(hmax)}`" if hmax is not None else f"`python -m scenarios gaits {spec_of(lsc)} --hmax H` (H the bound, mT)"
    if _is_path(lsc.library):
        folder = FsPath(lsc.library)
        if not (folder / LIBRARY_FILE).is_file():
            raise ValueError(f"[{lsc.name}] no gait library in {str(folder)!r} ({LIBRARY_FILE} missing): build one with {how}")
        _same_swimmer(lsc, folder)
        return folder
    alpha0 = lsc.base.params.rest_angles_rad[-1]
    tags = [lsc.library] if hmax is None else [library_tag(lsc.library, hmax), library_tag(lsc.library, hmax, alpha0)]
    found = [root / tag for root in _roots(out_root) for tag in tags if (root / tag / LIBRARY_FILE).is_file()]
    for folder in found:
        if _params_of(folder) == lsc.base.params:
            return folder
    if found:
        _same_swimmer(lsc, found[0])
    where = f"no gait library {tags[0]!r} under " + " or ".join(repr(str(r)) for r in _roots(out_root))
    if hmax is None:
        raise ValueError(f"[{lsc.name}] {where}: set [longrange] hmax_mT and build one with {how}")
    length, T = lsc.base.path.length(lsc.base.T_s), lsc.base.T_s
    fixed = lsc.settings.mode == "fixed_T"
    raise speed_infeasible(
        v_need=length / T if fixed else float("nan"), length_um=length, T_s=T if fixed else None, hmax_mT=hmax,
        strokes=available_strokes(lsc, out_root), figures={"length_um": length}, build=build, prefix=f"[{lsc.name}] {where}",
    )


def _same_swimmer(lsc: LongRangeScenario, folder: FsPath) -> None:
    """ValueError unless the library in ``folder`` is for the scenario's swimmer."""
    params = _params_of(folder)
    if params is None or params == lsc.base.params:
        return
    hmax = lsc.settings.hmax_mT
    raise ValueError(
        f"[{lsc.name}] the gait library in {str(folder)!r} is for another swimmer ({_swimmer(params)}) than the scenario's "
        f"({_swimmer(lsc.base.params)}): build one for the scenario's swimmer with: "
        f"{build_command(lsc)(hmax if hmax is not None else _library_bound(folder))}"
    )


def _library_bound(folder: FsPath) -> float:
    try:
        return float(json.loads((folder / LIBRARY_FILE).read_text(encoding="utf-8"))["hmax_mT"])
    except (OSError, ValueError, KeyError, TypeError):
        return 0.0


def load_family(lsc: LongRangeScenario, out_root: FsPath, model: SwimmerModel, log: Any = print) -> tuple[GaitFamily, dict[str, Any]]:
    """The stroke family of the scenario's library: an existing family.json of the same library
    (same digest) in OUT/*/ or the repository's results/*/ if there is one, else fitted now
    (CVODES on every node; tens of seconds, a line per steer node with the time left)."""
    from ocp.gait import GaitLibrary  # the gait module's library format

    folder = library_folder(lsc, out_root)
    library = GaitLibrary.load(folder)
    _same_swimmer(lsc, folder)
    try:
        family_gaits(library)  # the gaits can make a family (checked before any saved family is taken)
    except ValueError as err:
        raise ValueError(f"[{lsc.name}] gait library {str(folder)!r}: {err}; rebuild it with: "
                         f"{build_command(lsc)(library.hmax_mT)}") from None
    digest = library_digest(library)
    info = {"library_folder": str(folder), "library_digest": digest, "gaits": [g.name for g in library.gaits]}
    for cand in sorted(FsPath(out_root).glob("*/family.json")) + sorted(repo_results().glob("*/family.json")):
        try:
            d = json.loads(cand.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            continue
        if d.get("digest") == digest and d.get("format_version") == FAMILY_FORMAT_VERSION:
            info["family_source"] = str(cand)
            return GaitFamily.from_dict(d), info
    log(f"[{lsc.name}] fitting the stroke family to {folder} (CVODES on every node) ...")
    fam = fit_family(library, model, progress=lambda s: log(f"[{lsc.name}] {s}"))
    info["family_source"] = "fitted"
    log(f"[{lsc.name}] family: {len(fam.names)} gaits, {fam.stats['nodes']} nodes, {fam.stats['cpu_s']:.1f} s CPU; "
        f"multiplier per cycle {fam.stats['multiplier_range'][0]:.3g}-{fam.stats['multiplier_range'][1]:.3g}")
    return fam, info


def family_summary(fam: GaitFamily, info: dict[str, Any]) -> dict[str, Any]:
    """summary.json's "family" entry."""
    return {**info, "gaits_blended": list(fam.names), "turns_rad": fam.turns.tolist(), "period_s": fam.period * fam.params.scales.time_s,
            "nodes": fam.stats.get("nodes"), "check_error_rel": fam.stats.get("check_error_rel"),
            "multiplier_range": fam.stats.get("multiplier_range"), "fit_cpu_s": fam.stats.get("cpu_s")}


__all__ = ["GAITS_DIR", "LIBRARY_FILE", "available_strokes", "build_command", "family_summary", "library_folder", "library_tag",
           "load_family", "repo_results", "spec_of"]
