"""The execution package as the boat reads it: what a wrong file says."""

from __future__ import annotations

import json

import pytest

from shared.errors import PolicyError
from shared.messages import ExecutionPackage
from tests.fixtures.instances import reference_cases


def test_an_instance_given_for_a_package_is_named_as_such():
    instance = dict(reference_cases())["lake_3"]
    with pytest.raises(PolicyError, match="a PCCTP instance, not an execution package"):
        ExecutionPackage.parse(json.dumps(instance), "lake.json")


def test_a_broken_package_names_the_line():
    with pytest.raises(PolicyError, match=r"package\.json: not valid JSON \(line 1"):
        ExecutionPackage.parse('{"execution": ', "package.json")
