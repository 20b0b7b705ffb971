"""What the solver section (:mod:`benchmarks.solver`) measures: its run configuration, full and
``--quick``."""

from __future__ import annotations

from dataclasses import dataclass

from benchmarks import speed


@dataclass(frozen=True)
class RunConfig:
    """What one run of the solver section measures.

    Attributes:
        scaling_N: N for the product on the benchmark grid (elements=1).
        default_grid_N: further N for the product on its default grid (the textbook N
            are always run on it, side by side).
        jit_N: further N for the product with ``solve(..., jit=True)`` (benchmark grid;
            the textbook N are always run with it, side by side).
        textbook_N: N for the textbook reference (and the side-by-side ratios).
        warm_N: N of the warm-start comparison (the cascade solves N/2 first).
        default_grid_warm: also run the warm starts on the product's default grid.
        textbook_max_iter: Ipopt iteration cap of the textbook (reported when reached).
        repeats: side-by-side repeats at each textbook N (the best wall time per iteration is kept).
        side_by_side_jit: also run the product with JIT side by side.
        solve_wall_cap_s: Ipopt wall-time cap of every single solve (s).
        profile_N: N of the per-callback profile and of the JIT what-if.
        jit_profile: also measure the product's NLP with its element Functions compiled.
        scaling_profile_N: N of the per-iteration profile of the first iterations.
        scaling_profile_iters: iterations of that profile (Ipopt max_iter).
        side_by_side_fatrop: also run the product with fatrop side by side (jit).
        speed: the speed part (benchmarks/speed.py).
        quick: tiny sizes for the test suite.
    """

    scaling_N: tuple[int, ...] = (50, 100, 200, 400, 800, 1600)
    default_grid_N: tuple[int, ...] = ()
    jit_N: tuple[int, ...] = (400,)
    textbook_N: tuple[int, ...] = (50, 100)
    warm_N: int = 100
    default_grid_warm: bool = False
    textbook_max_iter: int = 300
    repeats: int = 3
    side_by_side_jit: bool = True
    solve_wall_cap_s: float = 240.0
    profile_N: int = 100
    jit_profile: bool = True
    scaling_profile_N: tuple[int, ...] = (100, 1600)
    scaling_profile_iters: int = 15
    side_by_side_fatrop: bool = True
    speed: speed.SpeedConfig = speed.SpeedConfig()
    quick: bool = False


QUICK = RunConfig(
    scaling_N=(8, 16),
    default_grid_N=(8,),
    jit_N=(),
    textbook_N=(8, 16),
    warm_N=16,
    default_grid_warm=False,
    textbook_max_iter=200,
    repeats=1,
    side_by_side_jit=False,
    solve_wall_cap_s=60.0,
    profile_N=8,
    jit_profile=False,
    scaling_profile_N=(8, 16),
    scaling_profile_iters=5,
    side_by_side_fatrop=True,
    speed=speed.QUICK_SPEED,
    quick=True,
)
"""The configuration of ``--quick``."""


__all__ = ["QUICK", "RunConfig"]
