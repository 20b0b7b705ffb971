"""Compiling CasADi Functions to C, with an on-disk cache of the compiled libraries.

The one compile machinery of the project (``ocp.jit`` re-exports it for the collocation's
element Functions; :mod:`models.propagate` compiles its stepping Functions with it). A
Function's generated C source is compiled by the system C compiler into a shared library
and loaded with ``casadi.external``. The libraries are kept in a cache folder, keyed by the
SHA-256 of the C source, the compiler (its resolved path and ``--version``), the flags and
CasADi's version, so a Function compiled once on a machine is loaded the next time in
milliseconds instead of compiled again (1-8 s for the collocation element Functions).

The folder is ``$OCP_JIT_CACHE`` when that variable is set (``off`` or an empty value:
no cache, every compile goes to a temporary folder), else
``$XDG_CACHE_HOME/microswimmer-ocp/jit``, else ``~/.cache/microswimmer-ocp/jit``. A library
is compiled into a temporary file inside the cache folder and moved into place with
``os.replace``, so a concurrent or interrupted compile never leaves a half-written library
under its final name. Deleting the folder is always safe. When the folder cannot be
created or written, compiling falls back to a temporary folder (no cache). When no C
compiler works, :func:`compiled_or_interpreted` hands back the uncompiled Functions with the
reason, so a caller runs on CasADi's interpreter instead.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path as FsPath

import casadi as ca

CACHE_ENV: str = "OCP_JIT_CACHE"
"""Environment variable naming the cache folder ("off" or empty: no cache)."""
CACHE_SUBDIR: tuple[str, ...] = ("microswimmer-ocp", "jit")
"""The cache folder under the user's cache directory."""
CACHE_OFF: tuple[str, ...] = ("", "off", "0", "no", "none")
"""Values of CACHE_ENV that turn the cache off."""
KEY_DIGITS: int = 24
"""Hex digits of the SHA-256 kept in a library's file name."""
COMPILER_VERSION_TIMEOUT_S: float = 10.0
"""Time allowed for ``compiler --version`` (s)."""
LIB_SUFFIX: str = ".so"
"""Shared-library suffix."""


@dataclass(frozen=True)
class Compiled:
    """The outcome of :func:`compile_functions`.

    Attributes:
        functions: name → compiled Function (``casadi.external``), or None on failure.
        failure: "" on success, else one line saying why (no compiler, compiler error).
        from_cache: names loaded from the on-disk cache without compiling.
    """

    functions: dict[str, ca.Function] | None
    failure: str
    from_cache: tuple[str, ...] = ()


def cache_dir() -> FsPath | None:
    """The cache folder (see the module docstring), or None when the cache is off."""
    env = os.environ.get(CACHE_ENV)
    if env is not None:
        return None if env.strip().lower() in CACHE_OFF else FsPath(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return FsPath(base, *CACHE_SUBDIR)


def c_source(f: ca.Function | Sequence[ca.Function], name: str | None = None) -> str:
    """The C source CasADi generates for ``f`` (no header): one Function, or several in one
    file (their shared dependencies written once); ``name`` names the file (default: the
    first Function's name), which only matters to the generator."""
    funcs = [f] if isinstance(f, ca.Function) else list(f)
    if not funcs:
        raise ValueError("c_source needs at least one Function")
    with tempfile.TemporaryDirectory(prefix="ocp_cg_") as tmp:
        fname = f"{name or funcs[0].name()}.c"
        cg = ca.CodeGenerator(fname, {"with_header": False})
        for fun in funcs:
            cg.add(fun)
        cg.generate(tmp + os.sep)
        return FsPath(tmp, fname).read_text(encoding="utf-8")


@functools.lru_cache(maxsize=8)
def _compiler_identity(path: str, mtime_ns: int) -> str:
    """``path`` and the first line of ``path --version`` (memoised per binary and mtime)."""
    try:
        out = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=COMPILER_VERSION_TIMEOUT_S, check=False)
        first = (out.stdout or out.stderr).strip().splitlines()
        return f"{path}|{first[0] if first else ''}"
    except (OSError, subprocess.SubprocessError):
        return path


def compiler_identity(compiler: str) -> str | None:
    """The resolved compiler and its version line, or None when ``compiler`` is not on PATH."""
    cc = shutil.which(compiler)
    if cc is None:
        return None
    real = os.path.realpath(cc)
    try:
        mtime = os.stat(real).st_mtime_ns
    except OSError:
        mtime = 0
    return _compiler_identity(real, mtime)


def library_key(source: str, compiler_id: str, flags: tuple[str, ...]) -> str:
    """The cache key of one library: SHA-256 of the source, compiler, flags and CasADi version."""
    h = hashlib.sha256()
    for part in (source, compiler_id, "\0".join(flags), ca.__version__):
        h.update(part.encode("utf-8"))
        h.update(b"\0\0")
    return h.hexdigest()[:KEY_DIGITS]


def _library_name(name: str, key: str) -> str:
    return f"{name}_{key}{LIB_SUFFIX}"


def is_cached(sources: dict[str, str], compiler: str, flags: tuple[str, ...]) -> bool:
    """True when every source already has a compiled library in the cache folder."""
    folder, cid = cache_dir(), compiler_identity(compiler)
    if folder is None or cid is None:
        return False
    return all((folder / _library_name(n, library_key(src, cid, flags))).is_file() for n, src in sources.items())


def _writable_cache() -> FsPath | None:
    folder = cache_dir()
    if folder is None:
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return folder if os.access(folder, os.W_OK | os.X_OK) else None


def compile_functions(
    sources: dict[str, str], compiler: str, flags: tuple[str, ...], exports: dict[str, tuple[str, ...]] | None = None
) -> Compiled:
    """Compile each C source (library name → source) with ``compiler`` and ``flags``, one
    compiler process per source, run in parallel; load the libraries.

    A library exports the Function of its own name, or the names ``exports[name]`` lists
    (a source holding several Functions, :func:`c_source` of a sequence); ``functions`` of
    the result is keyed by Function name. Libraries already in the cache are loaded, not
    compiled; new ones are written into the cache atomically (temporary name, then
    ``os.replace``)."""
    cid = compiler_identity(compiler)
    if cid is None:
        return Compiled(None, f"no C compiler {compiler!r} on PATH")
    names = {lib: (exports or {}).get(lib, (lib,)) for lib in sources}
    cc = cid.split("|", 1)[0]
    folder = _writable_cache()
    out: dict[str, ca.Function] = {}
    hits: list[str] = []
    with tempfile.TemporaryDirectory(prefix="ocp_jit_") as tmp:
        jobs = []
        for name, src in sources.items():
            key = library_key(src, cid, flags)
            final = None if folder is None else folder / _library_name(name, key)
            if final is not None and final.is_file():
                try:
                    out.update({fn: ca.external(fn, str(final)) for fn in names[name]})
                    hits.append(name)
                    continue
                except RuntimeError:  # an unreadable library: compile it again over it
                    pass
            c_file = os.path.join(tmp, f"{name}.c")
            FsPath(c_file).write_text(src, encoding="utf-8")
            if final is None:
                lib = os.path.join(tmp, f"{name}{LIB_SUFFIX}")
            else:
                fd, lib = tempfile.mkstemp(prefix=f".{name}_", suffix=LIB_SUFFIX + ".part", dir=folder)
                os.close(fd)
            cmd = [cc, *flags, c_file, "-o", lib, "-lm"]
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            jobs.append((name, lib, final, proc))
        failure = ""
        for name, lib, final, proc in jobs:
            _, err = proc.communicate()
            if proc.returncode != 0:
                failure = failure or f"{name}: {err.strip().splitlines()[-1] if err.strip() else proc.returncode}"
                if final is not None:
                    _remove(lib)
                continue
            if final is not None:
                os.replace(lib, final)
                lib = str(final)
            if not failure:
                # loaded now, so a temporary file may go
                out.update({fn: ca.external(fn, lib) for fn in names[name]})
        if failure:
            return Compiled(None, f"compiling failed ({failure})")
    return Compiled(out, "", tuple(hits))


@dataclass(frozen=True)
class JitFunctions:
    """Functions to evaluate, compiled or not (:func:`compiled_or_interpreted`).

    Attributes:
        functions: name → Function (``casadi.external`` when compiled, else the original).
        compiled: True when ``functions`` are the compiled ones.
        note: how they came: "compiled", "loaded from the cache", "not asked" or the
            reason compiling failed (no compiler, compiler error).
    """

    functions: dict[str, ca.Function]
    compiled: bool
    note: str


def compiled_or_interpreted(
    library: str, functions: Sequence[ca.Function], compiler: str, flags: tuple[str, ...], *, jit: bool = True
) -> JitFunctions:
    """``functions`` compiled into one library named ``library`` (on-disk cache), or, when
    ``jit`` is False or compiling fails, the Functions themselves, with the reason."""
    funcs = {f.name(): f for f in functions}
    if not jit:
        return JitFunctions(funcs, False, "not asked")
    res = compile_functions({library: c_source(list(funcs.values()), library)}, compiler, flags, {library: tuple(funcs)})
    if res.functions is None:
        return JitFunctions(funcs, False, res.failure)
    return JitFunctions(dict(res.functions), True, "loaded from the cache" if res.from_cache else "compiled")


def _remove(path: str) -> None:
    try:
        os.remove(path)
    except OSError:
        pass


__all__ = [
    "CACHE_ENV",
    "Compiled",
    "JitFunctions",
    "c_source",
    "cache_dir",
    "compile_functions",
    "compiled_or_interpreted",
    "compiler_identity",
    "is_cached",
    "library_key",
]
