"""Compiling the collocation's element Functions: the machinery of :mod:`models.compile`.

The on-disk cache and the compile-to-shared-library code moved to :mod:`models.compile`, so
that ``models`` (the propagator) uses them without importing ``ocp``; the names stay
importable from here for ``ocp.collocation`` and its users. The compiler and its flags for
the element Functions are ``ocp.collocation.JIT_COMPILER`` and ``JIT_FLAGS``. The cache
folder, its variable ``OCP_JIT_CACHE`` and its key are unchanged.
"""

from __future__ import annotations

from models.compile import (
    CACHE_ENV,
    CACHE_OFF,
    CACHE_SUBDIR,
    COMPILER_VERSION_TIMEOUT_S,
    KEY_DIGITS,
    LIB_SUFFIX,
    Compiled,
    JitFunctions,
    c_source,
    cache_dir,
    compile_functions,
    compiled_or_interpreted,
    compiler_identity,
    is_cached,
    library_key,
)

__all__ = [
    "CACHE_ENV",
    "CACHE_OFF",
    "CACHE_SUBDIR",
    "COMPILER_VERSION_TIMEOUT_S",
    "KEY_DIGITS",
    "LIB_SUFFIX",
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
