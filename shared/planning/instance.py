"""The PCCTP instance document of `pcctp/FORMAT.md`, as pydantic models.

An instance is a lake graph: deterministic edges the boat can always use, stochastic edges that
are blocked with probability `p_block`, a start (and end) node and the sampling targets. Extra
keys (a name, reference results, geometry) are kept as they are.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Self

from pydantic import (
    ConfigDict,
    Field,
    StrictFloat,
    StrictInt,
    StrictStr,
    ValidationError,
    model_validator,
)

from shared.errors import InstanceError
from shared.inputs import StrictInput, misnamed

__all__ = [
    "Edge",
    "Instance",
    "Node",
    "NodeId",
    "Scenario",
    "ScenarioEdge",
    "format_validation_error",
    "json_syntax_error",
    "load_instance",
    "misnamed_nodes",
    "scaled",
]

NodeId = StrictInt | StrictStr
"""A node id: an integer or a string, unique within the instance."""


class Node(StrictInput):
    """A graph node; coordinates are optional and only used for maps and generators."""

    model_config = ConfigDict(extra="allow", frozen=True)

    id: NodeId
    x: StrictFloat | StrictInt | None = None
    y: StrictFloat | StrictInt | None = None
    lon: StrictFloat | StrictInt | None = None
    lat: StrictFloat | StrictInt | None = None


class Edge(StrictInput):
    """An undirected edge; stochastic when `p_block` > 0."""

    model_config = ConfigDict(extra="allow", frozen=True)

    u: NodeId
    v: NodeId
    cost: float = Field(ge=0, allow_inf_nan=False, description="metres of the shortest waterway")
    p_block: float = Field(default=0.0, ge=0, lt=1, allow_inf_nan=False)
    blocked_cost: float | None = Field(default=None, ge=0, allow_inf_nan=False)

    @property
    def stochastic(self) -> bool:
        return self.p_block > 0

    @property
    def attempt_cost_blocked(self) -> float:
        """What a failed attempt costs: `blocked_cost`, or the edge's cost when absent."""
        return self.cost if self.blocked_cost is None else self.blocked_cost


class ScenarioEdge(StrictInput):
    """A stochastic edge's blocking probability within one scenario."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    u: NodeId
    v: NodeId
    p_block: float = Field(
        gt=0, lt=1, allow_inf_nan=False, description="strictly between 0 and 1: 0.01, 0.99"
    )


class Scenario(StrictInput):
    """A latent environment state (low water, a strong wind): its prior weight, and the
    edges whose blocking probability differs from their own `p_block` in it."""

    model_config = ConfigDict(extra="allow", frozen=True)

    name: StrictStr
    weight: float = Field(gt=0, le=1, allow_inf_nan=False)
    p_block: list[ScenarioEdge] = Field(default_factory=list)


class Instance(StrictInput):
    """A PCCTP instance: graph, start and targets, validated as a whole.

    `scenarios` (optional, a key this project adds to the exchange format) correlates the
    edges: a mixture of scenarios, edges independent within each. A reader that ignores it
    sees each edge independent with its own `p_block`.
    """

    model_config = ConfigDict(extra="allow", frozen=True)

    nodes: list[Node] = Field(min_length=1)
    edges: list[Edge]
    start: NodeId
    targets: list[NodeId]
    scenarios: list[Scenario] | None = Field(default=None, min_length=1)

    @model_validator(mode="after")
    def _check_graph(self) -> Self:
        problems: list[str] = []
        ids: set[NodeId] = set()
        for i, node in enumerate(self.nodes):
            if node.id in ids:
                problems.append(
                    f"nodes[{i}].id: {node.id!r} appears twice; node ids must be unique"
                )
            ids.add(node.id)
        pairs: dict[frozenset[NodeId], int] = {}
        for i, edge in enumerate(self.edges):
            for end in ("u", "v"):
                node_id = getattr(edge, end)
                if node_id not in ids:
                    problems.append(
                        f"edges[{i}].{end}: node {node_id!r} is not in nodes; add it to nodes "
                        "or correct the edge"
                    )
            if edge.u == edge.v:
                problems.append(f"edges[{i}]: self-loop on node {edge.u!r}; remove the edge")
                continue
            pair = frozenset((edge.u, edge.v))
            if pair in pairs:
                problems.append(
                    f"edges[{i}]: duplicate edge between {edge.u!r} and {edge.v!r} (also "
                    f"edges[{pairs[pair]}]); keep at most one edge per pair of nodes"
                )
            else:
                pairs[pair] = i
            if edge.blocked_cost is not None and not edge.stochastic:
                problems.append(
                    f"edges[{i}].blocked_cost: only a stochastic edge (p_block > 0) can be "
                    "blocked; remove blocked_cost or give the edge a p_block"
                )
        if self.start not in ids:
            problems.append(f"start: node {self.start!r} is not in nodes")
        seen_targets: set[NodeId] = set()
        for i, target in enumerate(self.targets):
            if target not in ids:
                problems.append(f"targets[{i}]: node {target!r} is not in nodes")
            if target == self.start:
                problems.append(
                    f"targets[{i}]: {target!r} is the start; the start is never a target, "
                    "remove it from targets"
                )
            if target in seen_targets:
                problems.append(f"targets[{i}]: {target!r} is listed twice")
            seen_targets.add(target)
        problems += self._check_scenarios(pairs)
        if problems:
            raise ValueError("; ".join(problems))
        return self

    def _check_scenarios(self, pairs: dict[frozenset[NodeId], int]) -> list[str]:
        if not self.scenarios:
            return []
        problems = []
        total = sum(s.weight for s in self.scenarios)
        if abs(total - 1.0) > 1e-6:
            problems.append(
                f"scenarios: the weights sum to {total:g}; make them sum to 1 (they are the "
                "scenarios' prior probabilities)"
            )
        names: set[str] = set()
        for i, scenario in enumerate(self.scenarios):
            if scenario.name in names:
                problems.append(f"scenarios[{i}].name: {scenario.name!r} is used twice")
            names.add(scenario.name)
            listed: set[frozenset[NodeId]] = set()
            for j, entry in enumerate(scenario.p_block):
                pair = frozenset((entry.u, entry.v))
                where = f"scenarios[{i}].p_block[{j}]"
                edge = pairs.get(pair)
                if edge is None:
                    problems.append(
                        f"{where}: there is no edge between {entry.u!r} and {entry.v!r}; name "
                        "a stochastic edge of edges"
                    )
                elif not self.edges[edge].stochastic:
                    problems.append(
                        f"{where}: edges[{edge}] ({entry.u!r}-{entry.v!r}) is deterministic; "
                        "give it a p_block or leave it out of the scenario"
                    )
                if pair in listed:
                    problems.append(f"{where}: {entry.u!r}-{entry.v!r} is listed twice")
                listed.add(pair)
        return problems

    @property
    def stochastic_edges(self) -> list[Edge]:
        return [edge for edge in self.edges if edge.stochastic]

    @classmethod
    def parse(cls, data: Mapping[str, Any] | str | bytes) -> Instance:
        """Validate a mapping or JSON text, raising `InstanceError` with readable messages."""
        try:
            if isinstance(data, str | bytes):
                return cls.model_validate_json(data)
            return cls.model_validate(data)
        except ValidationError as exc:
            raise InstanceError(format_validation_error(exc, "instance")) from None

    def to_json(self, **kwargs: Any) -> str:
        return self.model_dump_json(exclude_none=True, **kwargs)


def format_validation_error(exc: ValidationError, what: str) -> str:
    """Turn a pydantic error into lines that name each field (`edges[2].cost`) and the fix."""
    lines = []
    for error in exc.errors():
        location = ""
        for part in error["loc"]:
            location += f"[{part}]" if isinstance(part, int) else (f".{part}" if location else part)
        message = error["msg"].removeprefix("Value error, ")
        lines.append(f"{location}: {message}" if location else message)
    return f"invalid {what}: " + "; ".join(lines)


def json_syntax_error(exc: json.JSONDecodeError) -> str:
    """Where a JSON text breaks, in words: "not valid JSON (line 3, column 7: ...)"."""
    return f"not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})"


def load_instance(path: str | Path) -> Instance:
    """Read an instance JSON file; every failure is an `InstanceError` naming the file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InstanceError(f"{path}: no such instance file") from None
    except OSError as exc:
        raise InstanceError(f"{path}: cannot read the instance ({exc.strerror})") from None
    try:
        json.loads(text)
    except json.JSONDecodeError as exc:
        raise InstanceError(f"{path}: {json_syntax_error(exc)}") from None
    try:
        instance = Instance.parse(text)
    except InstanceError as exc:
        raise InstanceError(f"{path}: {exc}") from None
    if why := misnamed_nodes(instance):
        raise InstanceError(f"{path}: {why}")
    return instance


def misnamed_nodes(instance: Instance) -> str | None:
    """Why the instance's node ids cannot enter (a name a page could render as markup), or
    None. Checked where an instance enters, not where a stored one is read."""
    bad = misnamed(node.id for node in instance.nodes)
    if not bad:
        return None
    return (
        f"node id {bad[0]!r} is not a name: node ids are integers or 1 to 64 letters, digits, "
        "'_' or '.'" + (f" ({len(bad)} such ids)" if len(bad) > 1 else "")
    )


def scaled(document: dict[str, Any], factor: float) -> dict[str, Any]:
    """An instance document with every coordinate (x, y) and every cost times `factor`: the
    same lake, larger or smaller, with the same optimal policy."""
    out: dict[str, Any] = json.loads(json.dumps(document))
    for node in out["nodes"]:
        for axis in ("x", "y"):
            if node.get(axis) is not None:
                node[axis] *= factor
    for edge in out["edges"]:
        edge["cost"] *= factor
    return out
