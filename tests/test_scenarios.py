"""Scenario files, the registry and the command line's handling of bad input.

The reference for each check is the documented contract: scenarios/registry.py (every error
names the file and the bad key or value) and scenarios/__main__.py (exit status 2 and one
line on bad input).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path as FsPath

import pytest

from scenarios.__main__ import EXIT_BAD_INPUT, main
from scenarios.registry import ScenarioError, get, load_file, names, registry

GOOD = """
description = "test circle"
T_s = 1.5e-4
theta0_rad = 0.0

[path]
type = "Circle"
radius_um = 1.0
period_s = 1.5e-4
heading_rad = -1.5707963268
counterclockwise = true

[ocp]
mode = "tube"
eps_um = 0.5
N = 10
"""


def _write(tmp_path: FsPath, text: str, name: str = "case.toml") -> FsPath:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_registry_loads_every_builtin_scenario() -> None:
    reg = registry()
    assert set(reg) == set(names())
    # the paper's four experiments, a point-to-point move and the product's showcase
    for required in ("line", "bad_line", "circle", "complex", "point_to_point", "rescue_line"):
        assert required in reg, f"missing scenario {required}"
    for sc in reg.values():
        sc.problem()  # each states a valid optimal-control problem
        if sc.regression is not None:
            sc.problem(sc.regression)


def test_good_file_loads(tmp_path: FsPath) -> None:
    sc = load_file(_write(tmp_path, GOOD))
    assert sc.name == "case"
    assert sc.problem().mode == "tube"
    assert sc.ocp.grid.N == 10


@pytest.mark.parametrize(
    "edit, needle",
    [
        (("T_s = 1.5e-4", "T_s = -1.0"), "T_s"),
        (("eps_um = 0.5", "eps_um = 0.0"), "eps_um"),
        (("N = 10", "N = 0"), "N"),
        (("N = 10", "Nn = 10"), "Nn"),
        (("radius_um = 1.0", "radius_um = -2.0"), "radius_um"),
        (('type = "Circle"', 'type = "Circel"'), "Circel"),
        (("[ocp]", "[ocp]\ndelta = -1.0"), "delta"),
        (("[ocp]", "[ocp]\ndelta = 1e6"), "delta"),
        (("[ocp]", "[ocp]\nhmax_mT = 0.0"), "hmax_mT"),
        (("[ocp]", "[ocp]\ndegree = 99"), "degree"),
        (("[ocp]", "[ocp]\nscheme = \"gauss\""), "scheme"),
        (("theta0_rad = 0.0", "theta0_rad = 0.0\nbogus = 1"), "bogus"),
        (("[path]", "[swimmer]\nlength_um = 0.0\n\n[path]"), "length_um"),
        (("[path]", "[swimmer]\nrest_angles_rad = [0.0, 4.0]\n\n[path]"), "rest_angles_rad"),
    ],
)
def test_bad_file_names_the_bad_value(tmp_path: FsPath, edit: tuple[str, str], needle: str) -> None:
    text = GOOD.replace(*edit)
    assert text != GOOD
    with pytest.raises(ScenarioError) as err:
        load_file(_write(tmp_path, text))
    assert needle in str(err.value)
    assert "case.toml" in str(err.value)


def test_unknown_name_suggests_closest() -> None:
    with pytest.raises(ScenarioError) as err:
        get("circel")
    assert "circle" in str(err.value)


def test_cli_bad_input_exit_status_two(tmp_path: FsPath, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["solve", "circel", "--out", str(tmp_path)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "circle" in err[0]
    bad = _write(tmp_path, GOOD.replace("eps_um = 0.5", "eps_um = -3.0"))
    assert main(["solve", str(bad), "--out", str(tmp_path)]) == EXIT_BAD_INPUT
    assert "eps_um" in capsys.readouterr().err
    # nothing was written for a rejected scenario
    assert not (tmp_path / "case").exists()


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["solve", "circle", "--N", "0"], "--N"),
        (["solve", "circle", "--eps", "abc"], "--eps"),
        (["solve", "circle", "--mode", "fast"], "--mode"),
        (["solve", "circle", "--eps", "-1", "--mode", "tube"], "eps_um"),
        (["solve", "circle", "--delta", "-0.5"], "delta"),
        (["solve", "circle", "--hmax", "0"], "hmax_mT"),
    ],
)
def test_cli_option_errors(tmp_path: FsPath, argv: list[str], needle: str) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "scenarios", *argv, "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == EXIT_BAD_INPUT, proc.stderr
    assert needle in proc.stderr
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_cli_help_everywhere() -> None:
    for argv in (["--help"], ["solve", "--help"], ["compare", "--help"], ["list", "--help"], ["controllability", "--help"]):
        proc = subprocess.run([sys.executable, "-m", "scenarios", *argv], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 0
        assert "usage" in proc.stdout
