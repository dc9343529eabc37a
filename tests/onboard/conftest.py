"""Fixtures of the boat's tests."""

from __future__ import annotations

import pytest

from tests.fixtures.instances import small_lake
from tests.fixtures.packages import write_package


@pytest.fixture
def package(tmp_path):
    """lake_3 shrunk to a mission of seconds, as the server would package it: (path, instance)."""
    instance = small_lake()
    return write_package(instance, tmp_path / "package.json"), instance
