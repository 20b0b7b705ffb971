"""Shared fixtures: the paper's swimmer, built once per test session."""

from __future__ import annotations

import pytest

from models import SwimmerParams, build_model
from models.swimmer import SwimmerModel


@pytest.fixture(scope="session")
def paper_params() -> SwimmerParams:
    """The Table values with the default rest angle α0 = π/4."""
    return SwimmerParams.paper()


@pytest.fixture(scope="session")
def paper_model(paper_params: SwimmerParams) -> SwimmerModel:
    """The CasADi model of the Table swimmer."""
    return build_model(paper_params)
