"""The command line's exit statuses, defined once.

0 every result verified; 1 a solver failed (its status and a hint on one line); 2 bad input
(the bad value named on one line); 3 a result was computed but not verified (which check
failed, by how much, what to try, on one line); 130 stopped by Ctrl-C or SIGTERM (what was
computed is saved, marked "interrupted").
"""

from __future__ import annotations

from collections.abc import Iterable

EXIT_OK: int = 0
"""Every result verified."""
EXIT_SOLVER_FAILED: int = 1
"""A solver failed (Ipopt's status and a hint on one line)."""
EXIT_BAD_INPUT: int = 2
"""Bad input (the bad value named on one line)."""
EXIT_UNVERIFIED: int = 3
"""A result was computed but its re-simulation does not confirm it."""
EXIT_INTERRUPTED: int = 130
"""Stopped by Ctrl-C or SIGTERM (128 + SIGINT, the shell's convention)."""


def worst(codes: Iterable[int]) -> int:
    """The status of several results: a failure outranks an unverified result, which
    outranks success (both are reported; the worse one is the status)."""
    codes = list(codes)
    if EXIT_INTERRUPTED in codes:
        return EXIT_INTERRUPTED
    if EXIT_SOLVER_FAILED in codes:
        return EXIT_SOLVER_FAILED
    return max(codes, default=EXIT_OK)


__all__ = ["EXIT_BAD_INPUT", "EXIT_INTERRUPTED", "EXIT_OK", "EXIT_SOLVER_FAILED", "EXIT_UNVERIFIED", "worst"]
