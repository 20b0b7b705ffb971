"""The execution study's statistics (ocp.control.stats).

Truths used: the Wilson score interval's closed form at k = 0 (z²/(n + z²)) and its symmetry
at k = n/2; numpy's percentiles for the quantiles.
"""

from __future__ import annotations

import numpy as np
import pytest

from ocp.control.stats import quantiles, wilson_interval


def test_wilson_interval():
    """The Wilson interval contains the observed fraction and is the known one at 0/100."""
    lo, hi = wilson_interval(0, 100)
    assert lo == pytest.approx(0.0, abs=1e-15) and hi == pytest.approx(3.8415 / (100 + 3.8415), rel=1e-4)  # z²/(n+z²)
    lo, hi = wilson_interval(50, 100)
    assert lo < 0.5 < hi and hi - 0.5 == pytest.approx(0.5 - lo)


def test_quantiles_over_the_finite_values_when_some_are_not():
    """All finite: numpy's percentiles of all values; with an infinite one (a diverged draw's
    error) the percentiles of the finite ones, the count of those, and the maximum inf."""
    x = np.array([3.0, 1.0, 2.0, 4.0])
    q = quantiles(x)
    assert q["median"] == np.percentile(x, 50) and q["p90"] == np.percentile(x, 90) and q["n_finite"] == 4
    q = quantiles(np.append(x, np.inf))
    assert q["median"] == np.percentile(x, 50) and q["n_finite"] == 4 and q["max"] == np.inf
    assert q["mean_finite"] == pytest.approx(2.5)
