"""The on-disk cache of compiled Functions (ocp.jit).

Truths: a compiled Function returns what the interpreted one returns (the same C
operations, 1e-12 relative leaves room for floating-point contraction); the second
compile of the same source with the same compiler and flags loads the cached library
instead of compiling (the compiler is not run: a compiler that does not exist would
fail); other flags are another key; nothing half-written stays in the folder; with the
cache off or unwritable compiling still works (a temporary folder). Every test uses its
own empty folder, as a fresh clone does.
"""

from __future__ import annotations

import shutil

import casadi as ca
import numpy as np
import pytest

from ocp import jit

COMPILER = "gcc"
FLAGS = ("-O0", "-shared", "-fPIC")
RTOL = 1e-12
"""Compiled and interpreted evaluations of the same expression (see the module docstring)."""

pytestmark = pytest.mark.skipif(shutil.which(COMPILER) is None, reason=f"no C compiler {COMPILER!r} on PATH")


def _function() -> ca.Function:
    x = ca.SX.sym("x", 3)
    return ca.Function("tiny", [x], [ca.vertcat(ca.sin(x[0]) * x[1], ca.exp(x[2]) + x[0] ** 3)])


def _check_values(compiled: ca.Function, f: ca.Function) -> None:
    x = np.array([0.3, -1.2, 0.7])
    np.testing.assert_allclose(np.asarray(compiled(x)).ravel(), np.asarray(f(x)).ravel(), rtol=RTOL, atol=0)


def test_second_compile_loads_from_the_cache(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv(jit.CACHE_ENV, str(tmp_path / "cache"))
    f = _function()
    src = {"tiny": jit.c_source(f)}
    assert not jit.is_cached(src, COMPILER, FLAGS)
    first = jit.compile_functions(src, COMPILER, FLAGS)
    assert first.failure == "" and first.from_cache == ()
    _check_values(first.functions["tiny"], f)
    files = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert len(files) == 1 and files[0].startswith("tiny_") and files[0].endswith(jit.LIB_SUFFIX)
    assert jit.is_cached(src, COMPILER, FLAGS)
    second = jit.compile_functions(src, COMPILER, FLAGS)
    assert second.from_cache == ("tiny",)
    _check_values(second.functions["tiny"], f)
    # other flags: another key, another library
    third = jit.compile_functions(src, COMPILER, ("-O1", "-shared", "-fPIC"))
    assert third.from_cache == ()
    assert len(list((tmp_path / "cache").iterdir())) == 2


def test_failed_compile_leaves_nothing_in_the_cache(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv(jit.CACHE_ENV, str(tmp_path / "cache"))
    res = jit.compile_functions({"tiny": jit.c_source(_function())}, COMPILER, ("-this-flag-does-not-exist",))
    assert res.functions is None and "compiling failed" in res.failure
    assert list((tmp_path / "cache").iterdir()) == []


@pytest.mark.parametrize("setting", ["off", "unwritable"])
def test_compiling_works_without_a_usable_cache(tmp_path, monkeypatch, setting: str) -> None:
    if setting == "off":
        monkeypatch.setenv(jit.CACHE_ENV, "off")
        assert jit.cache_dir() is None
    else:
        blocker = tmp_path / "a_file"
        blocker.write_text("not a folder", encoding="utf-8")
        monkeypatch.setenv(jit.CACHE_ENV, str(blocker / "cache"))
    f = _function()
    res = jit.compile_functions({"tiny": jit.c_source(f)}, COMPILER, FLAGS)
    assert res.failure == ""
    _check_values(res.functions["tiny"], f)


def test_default_folder_follows_xdg(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv(jit.CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert jit.cache_dir() == tmp_path.joinpath(*jit.CACHE_SUBDIR)


def test_missing_compiler_is_reported(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv(jit.CACHE_ENV, str(tmp_path))
    res = jit.compile_functions({"tiny": jit.c_source(_function())}, "no-such-compiler-xyz", FLAGS)
    assert res.functions is None and "no C compiler" in res.failure
