"""Scenario files, the registry and the command line's handling of bad input.

The reference for each check is the documented contract: scenarios/registry.py (every error
names the file and the bad key or value) and scenarios/__main__.py (exit status 2 and one
line on bad input).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path as FsPath

import numpy as np
import pytest

from scenarios.__main__ import EXIT_BAD_INPUT, main
from scenarios.registry import ScenarioError, get, load_file, names, registry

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


def test_good_file_loads(scenario_file) -> None:
    sc = load_file(scenario_file())
    assert sc.name == "case"
    assert sc.problem().mode == "tube"
    assert sc.ocp.grid.N == 6
    assert sc.Z0 is None and sc.compare_eps_um == (0.5, 1.0)


def test_start_state_from_the_file(scenario_file, short_circle_toml: str) -> None:
    # Z0 given in the file: the Problem and the explicit method start from it
    z0 = [0.0, 0.0, 0.3, 0.1, 0.6]
    sc = load_file(scenario_file(short_circle_toml.replace("theta0_rad = 0.0", f"Z0 = {z0}")))
    assert sc.Z0 == tuple(z0)
    np.testing.assert_array_equal(sc.problem().initial_state, z0)
    ex = sc.explicit_solution()
    np.testing.assert_allclose(ex.Z[0], z0, atol=1e-12)


@pytest.mark.parametrize(
    "edit, needle",
    [
        (("T_s = 1.5e-4", "T_s = -1.0"), "T_s"),
        (("eps_um = 0.5", "eps_um = 0.0"), "eps_um"),
        (("N = 6", "N = 0"), "N"),
        (("N = 6", "Nn = 6"), "Nn"),
        (("N = 6", "N = 2.5"), "N"),
        (("radius_um = 1.0", "radius_um = -2.0"), "radius_um"),
        (('type = "Circle"', 'type = "Circel"'), "Circel"),
        (("[ocp]", "[ocp]\ndelta = -1.0"), "delta"),
        (("[ocp]", "[ocp]\ndelta = 1e6"), "delta"),
        (("[ocp]", "[ocp]\nhmax_mT = 0.0"), "hmax_mT"),
        (("[ocp]", "[ocp]\ndegree = 99"), "degree"),
        (("[ocp]", "[ocp]\nscheme = \"gauss\""), "scheme"),
        (("[ocp]", "[ocp]\nresim_tol_um = -1.0"), "resim_tol_um"),
        (("[ocp]", "[ocp]\nmax_wall_time_s = 0"), "max_wall_time_s"),
        (("N = 6", "N = 6\nmax_iter = 0"), "max_iter"),
        (("N = 6", 'N = 6\nmax_iter = "many"'), "max_iter"),
        (("eps_um = [0.5, 1.0]", "eps_um = [0.5, -1.0]"), "eps_um[1]"),
        (("theta0_rad = 0.0", "theta0_rad = 0.0\nbogus = 1"), "bogus"),
        (("theta0_rad = 0.0", "Z0 = [0.0, 0.0, 0.0]"), "Z0"),
        (("theta0_rad = 0.0", "Z0 = [1.0, 0.0, 0.0, 0.0, 0.7]"), "path's start"),
        (("theta0_rad = 0.0", 'Z0 = [0.0, 0.0, 0.0, 0.0, "x"]'), "Z0[4]"),
        (("[path]", "[swimmer]\nlength_um = 0.0\n\n[path]"), "length_um"),
        (("[path]", "[swimmer]\nrest_angles_rad = [0.0, 4.0]\n\n[path]"), "rest_angles_rad"),
    ],
)
def test_bad_file_names_the_bad_value(scenario_file, short_circle_toml: str, edit: tuple[str, str], needle: str) -> None:
    text = short_circle_toml.replace(*edit)
    assert text != short_circle_toml
    with pytest.raises(ScenarioError) as err:
        load_file(scenario_file(text))
    assert needle in str(err.value)
    assert "case.toml" in str(err.value)
    assert "\n" not in str(err.value)


def test_unreadable_scenario_files(tmp_path: FsPath) -> None:
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    with pytest.raises(ScenarioError, match="folder.toml"):
        load_file(folder)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00T_s = 1")
    with pytest.raises(ScenarioError, match="binary.toml"):
        load_file(binary)


def test_unknown_name_suggests_closest() -> None:
    with pytest.raises(ScenarioError) as err:
        get("circel")
    assert "circle" in str(err.value)


def test_cli_bad_input_one_line_exit_two(
    tmp_path: FsPath, scenario_file, short_circle_toml: str, capsys: pytest.CaptureFixture[str]
) -> None:
    a_file = tmp_path / "not_a_folder"
    a_file.write_text("x")
    folder_toml = tmp_path / "dir.toml"
    folder_toml.mkdir()
    bad_eps = scenario_file(short_circle_toml.replace("eps_um = 0.5", "eps_um = -3.0"), name="bad.toml")
    cases = [
        (["solve", "circel", "--out", str(tmp_path)], "circle"),
        (["solve", str(bad_eps), "--out", str(tmp_path)], "eps_um"),
        (["solve", "line", "--out", str(a_file)], "not_a_folder"),
        (["solve", "line", "--out", "/proc/no_results_here"], "/proc"),
        (["solve", str(folder_toml), "--out", str(tmp_path)], "dir.toml"),
        (["solve", "line", "--degree", "10", "--out", str(tmp_path)], "degree"),
        (["solve", "line", "--N", "2.5", "--out", str(tmp_path)], "--N"),
        (["solve", "line", "--max-iter", "0", "--out", str(tmp_path)], "--max-iter"),
        (["solve", "line", "--delta", "nan", "--out", str(tmp_path)], "delta"),
        (["solve", "line", "--resim-tol", "-1", "--out", str(tmp_path)], "resim_tol_um"),
        (["solve", "line", "--max-wall-time", "0", "--out", str(tmp_path)], "max_wall_time_s"),
        (["compare", "circel", "--out", str(tmp_path)], "circle"),
        (["readme", "--out", str(tmp_path / "missing")], "missing"),
        (["readme", "--out", str(tmp_path)], "no scenario results"),
    ]
    for argv, needle in cases:
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse errors exit from inside parse_args
            code = exc.code
        err = capsys.readouterr().err
        assert code == EXIT_BAD_INPUT, (argv, err)
        assert len(err.strip().splitlines()) == 1 and needle in err, (argv, err)
        assert "Traceback" not in err
    # nothing was written for a rejected command
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml", "dir.toml", "not_a_folder"]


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


def test_scenario_error_is_a_spec_error_and_offers_close_keys(scenario_file, short_circle_toml: str) -> None:
    """The loader's errors are the house's TOML errors (scenarios.specs: a ValueError), and an
    unknown key comes with the closest allowed ones."""
    from scenarios.specs import SpecError

    with pytest.raises(ScenarioError) as err:
        load_file(scenario_file(short_circle_toml.replace("N = 6", "Nn = 6")))
    assert isinstance(err.value, SpecError)
    assert "did you mean N" in str(err.value) and "[ocp]" in str(err.value)
    with pytest.raises(ScenarioError, match="did you mean T_s"):
        load_file(scenario_file(short_circle_toml.replace("T_s = 1.5e-4", "T_s = 1.5e-4\nT_S = 1.0")))
