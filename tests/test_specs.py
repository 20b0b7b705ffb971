"""The TOML helper (scenarios/specs.py): a loader's own error class through errors_as.

Truth: the contract in the docstrings (the same message, the loader's class, other errors
untouched).
"""

from __future__ import annotations

import pytest

from scenarios import specs


class LoaderError(specs.SpecError):
    """A loader's own error class."""


def test_errors_as_raises_the_loaders_class_with_the_same_message() -> None:
    @specs.errors_as(LoaderError)
    def load(value: object) -> float:
        return specs.number("case.toml", "T_s", value, positive=True)

    assert load(2) == 2.0
    with pytest.raises(LoaderError) as err:
        load(-1.0)
    assert str(err.value) == "case.toml: T_s must be positive, got -1.0"
    with pytest.raises(LoaderError, match="did you mean N"):
        with specs.errors_as(LoaderError):
            specs.check_keys("case.toml", "ocp", ["Nn"], ["N", "degree"])


def test_errors_as_leaves_other_errors_alone() -> None:
    with pytest.raises(KeyError):
        with specs.errors_as(LoaderError):
            raise KeyError("not a spec error")
    original = LoaderError("already the loader's")
    with pytest.raises(LoaderError) as err:
        with specs.errors_as(LoaderError):
            raise original
    assert err.value is original
