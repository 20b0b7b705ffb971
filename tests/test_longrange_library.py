"""The gait library of a long-range scenario (scenarios/longrange/library.py) and its file
(scenarios/longrange/spec.py): every message names the folder and the command.

Libraries are copies of the committed results/gaits/steering_50mT (its library.json and gait
CSVs) with the swimmer or the verification flags edited; the swimmer a library is for is what
its library.json says (the truth the lookup must follow). No computation runs: each case fails
or resolves while the scenario's library is looked up.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path as FsPath

import pytest

from models.params import SwimmerParams
from models.swimmer import build_model
from scenarios.__main__ import main as cli
from scenarios.exit_codes import EXIT_BAD_INPUT
from scenarios.longrange import LongRangeSpecError, get, library_folder, load_family
from scenarios.registry import ScenarioError
from scenarios.specs import SpecError

ROOT = FsPath(__file__).resolve().parents[1]
SHORT = ROOT / "tests" / "data" / "longrange_short.toml"
LIB_50 = ROOT / "results" / "gaits" / "steering_50mT"
ALPHA0_RAD: float = math.pi / 2
"""Another rest angle than the Table swimmer's π/4 (the issue's case)."""
FOUR_LINKS = SwimmerParams(magnetization_A_um2=(1.6, 2.4, 3.2, 3.2), stiffness_N_um=(8.3e-7, 8.3e-7, 8.3e-7),
                           rest_angles_rad=(0.0, math.pi / 4, 0.0))
"""A 4-link swimmer (not a matter of α0 alone)."""


def _scenario(tmp_path: FsPath, params: SwimmerParams | None = None, extra: str = "") -> FsPath:
    """The short move's file, for another swimmer and with extra [longrange] lines."""
    text = SHORT.read_text()
    if params is not None:
        rows = "\n".join(f"{k} = {json.dumps(list(v) if isinstance(v, tuple) else v)}" for k, v in params.to_dict().items())
        text = text.replace("\n[path]", f"\n[swimmer]\n{rows}\n\n[path]", 1)
    path = tmp_path / "move.toml"
    path.write_text(text + extra)
    return path


def _copy_library(src: FsPath, dest: FsPath, params: SwimmerParams | None = None, verified: bool = True) -> FsPath:
    dest.mkdir(parents=True)
    for f in list(src.glob("*.csv")) + [src / "library.json"]:
        shutil.copy(f, dest / f.name)
    meta = json.loads((dest / "library.json").read_text())
    if params is not None:
        meta["params"] = params.to_dict()
    for g in meta["gaits"]:
        g["verified"] = verified
    (dest / "library.json").write_text(json.dumps(meta))
    return dest


def test_a_library_built_with_alpha0_is_found(tmp_path):
    """`python -m scenarios gaits steering --hmax 50 --alpha0 X` writes steering_50mT_alpha0_<x>rad:
    a scenario of that swimmer with library = "steering" finds it (and not the Table one)."""
    params = SwimmerParams.paper(ALPHA0_RAD)
    lib = _copy_library(LIB_50, tmp_path / "gaits" / f"steering_50mT_alpha0_{ALPHA0_RAD:.4g}rad", params)
    lsc = get(str(_scenario(tmp_path, params)))
    assert lsc.base.params == params
    assert library_folder(lsc, tmp_path) == lib


@pytest.mark.parametrize("params, command", [
    (SwimmerParams.paper(ALPHA0_RAD), f"python -m scenarios gaits steering --hmax 50 --alpha0 {ALPHA0_RAD!r}"),
    (FOUR_LINKS, "python -m scenarios gaits SPEC.toml --hmax 50, SPEC.toml being scenarios/data/gaits/steering.toml with "
                 "the scenario's [swimmer] table"),
])
def test_a_library_for_another_swimmer_names_the_folder_and_the_command(tmp_path, capsys, params, command):
    """The Table swimmer's library for a scenario with α0 = π/2, or with 4 links: exit 2, one
    line saying it is for another swimmer, which, the folder, and the command that builds one
    for the scenario's swimmer."""
    code = cli(["solve", str(_scenario(tmp_path, params)), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == EXIT_BAD_INPUT and len(err) == 1, err
    assert "is for another swimmer" in err[0] and str(LIB_50) in err[0] and command in err[0]
    assert f"{params.n_links} links" in err[0]


def test_a_library_without_verified_gaits_names_the_folder_and_the_command(tmp_path):
    """A library whose gaits are all unverified (a committed family of the same gaits exists,
    and is not used for it): ValueError naming the folder and the command that rebuilds it."""
    lib = _copy_library(LIB_50, tmp_path / "gaits" / "steering_50mT", verified=False)
    lsc = get(str(_scenario(tmp_path)))
    with pytest.raises(ValueError) as info:
        load_family(lsc, tmp_path, build_model(lsc.base.params), log=lambda _s: None)
    msg = str(info.value)
    assert "no verified gaits" in msg and str(lib) in msg and "python -m scenarios gaits steering --hmax 50" in msg


def test_an_unknown_longrange_key_gets_the_close_names(tmp_path):
    """A misspelt [longrange] key: a SpecError (and a ScenarioError) naming the file, the key
    and the closest allowed keys."""
    with pytest.raises(LongRangeSpecError) as info:
        get(str(_scenario(tmp_path, extra="hmax_mt = 50.0\n")))
    msg = str(info.value)
    assert isinstance(info.value, SpecError) and isinstance(info.value, ScenarioError)
    assert str(tmp_path / "move.toml") in msg and "'hmax_mt'" in msg and "did you mean hmax_mT" in msg


@pytest.mark.parametrize("line, named", [("horizon = 0\n", "[longrange] horizon must be an integer >= 1, got 0"),
                                         ("window = 2.5\n", "[longrange] window must be an integer, got 2.5"),
                                         ("eps_study_um = [3.0, -1.0]\n", "[longrange] eps_study_um[1] must be positive, got -1.0"),
                                         ("anchor = \"body\"\n", "[longrange] anchor must be one of")])
def test_a_bad_longrange_value_is_named(tmp_path, line, named):
    """A bad [longrange] value: the file, the key and the value named (the product's one TOML helper)."""
    with pytest.raises(LongRangeSpecError, match=r"move\.toml") as info:
        get(str(_scenario(tmp_path, extra=line)))
    assert named in str(info.value)
