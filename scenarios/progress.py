"""A minimal text progress bar on standard error (sweeps and batches)."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

BAR_WIDTH: int = 30
"""Characters of the bar."""


def progress(items: Iterable[T], total: int, label: str, enabled: bool = True) -> Iterator[T]:
    """Yield ``items``, drawing ``label [####    ] k/total  elapsed`` after each."""
    start = time.perf_counter()

    def draw(k: int) -> None:
        if not enabled:
            return
        filled = int(BAR_WIDTH * k / max(total, 1))
        bar = "#" * filled + " " * (BAR_WIDTH - filled)
        sys.stderr.write(f"\r{label} [{bar}] {k}/{total}  {time.perf_counter() - start:6.1f} s")
        if k == total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    draw(0)
    for k, item in enumerate(items, start=1):
        yield item
        draw(k)
