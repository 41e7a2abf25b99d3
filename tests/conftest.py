"""Shared fixtures: the paper's path and formation, built once per test module."""

from __future__ import annotations

import pytest

from robot_agent.geometry import Formation, Path


@pytest.fixture(scope="module")
def lemniscate() -> Path:
    """Eq. 16 with a = 2.3 m."""
    return Path.lemniscate()


@pytest.fixture(scope="module")
def paper() -> Formation:
    """The paper's triangle → column → triangle formation."""
    return Formation.paper()
