"""Fixtures of the API's tests."""

from __future__ import annotations

import pytest

from tests.fixtures.jobs import planner_client


@pytest.fixture
def lake_client(tmp_path, synthetic_lake):
    root = synthetic_lake.catalog.parent.parent
    client, headers = planner_client(
        tmp_path, workers=1, data_dir=tmp_path / "data", catalog_roots=[root]
    )
    return client, headers
