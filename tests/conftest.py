"""A synthetic lake, written once per test session (real GeoTIFFs, a static STAC catalogue)."""

from __future__ import annotations

import pytest

from server.imagery.synthetic import SyntheticLake, write_synthetic_lake


@pytest.fixture(scope="session")
def synthetic_lake(tmp_path_factory) -> SyntheticLake:
    return write_synthetic_lake(tmp_path_factory.mktemp("lake"), size=300, scenes=12, seed=3)
