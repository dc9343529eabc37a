"""The policy document of `pcctp/FORMAT.md`: model, statistics, and a world-by-world walker.

The walker reads only the instance and the policy (not the solver's internals): it replays the
policy in one world, checks every step against the format's semantics and adds up the cost.
Averaging it over all 2**k worlds is how tests check a solver's reported expected cost.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Self

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from shared.errors import PolicyError
from shared.planning.blocking import BlockingModel, blocking_model
from shared.planning.instance import Edge, Instance, NodeId, format_validation_error

__all__ = [
    "Branch",
    "BranchOutcome",
    "Decision",
    "Policy",
    "PolicyStatistics",
    "WorldOutcome",
    "branch_outcomes",
    "branches",
    "document_sha256",
    "load_policy",
    "policy_sha256",
    "policy_statistics",
    "walk",
    "world_outcomes",
]


def document_sha256(document: Mapping[str, Any]) -> str:
    """SHA-256 of a JSON document in canonical form (sorted keys, no spaces, UTF-8): what the
    server announces for a policy and the boat checks before it runs one."""
    text = json.dumps(document, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256(text.encode()).hexdigest()


def policy_sha256(policy: Policy) -> str:
    """SHA-256 of a policy in canonical form: its model's JSON without the fields it leaves
    out, so the document the server stored and the package the boat parsed hash alike."""
    return document_sha256(policy.model_dump(mode="json", exclude_none=True))


class Decision(BaseModel):
    """A path to travel, then an attempt with one subtree per outcome, or the end."""

    model_config = ConfigDict(extra="allow")

    path: list[NodeId] = Field(min_length=1)
    attempt: tuple[NodeId, NodeId] | None = None
    if_traversable: Decision | None = None
    if_blocked: Decision | None = None

    @model_validator(mode="after")
    def _check_shape(self) -> Self:
        if self.attempt is None:
            if self.if_traversable is not None or self.if_blocked is not None:
                raise ValueError("a decision without attempt ends the mission: it has no subtrees")
            return self
        if self.if_traversable is None or self.if_blocked is None:
            raise ValueError("a decision with an attempt needs if_traversable and if_blocked")
        if self.attempt[0] != self.path[-1]:
            raise ValueError(
                f"attempt starts at {self.attempt[0]!r} but the path ends at {self.path[-1]!r}"
            )
        if self.if_traversable.path[0] != self.attempt[1]:
            raise ValueError("if_traversable must start where the attempted edge leads")
        if self.if_blocked.path[0] != self.attempt[0]:
            raise ValueError("if_blocked must start where the attempt began")
        return self


class Policy(BaseModel):
    """A policy tree with its expected cost."""

    model_config = ConfigDict(extra="allow")

    expected_cost: float = Field(ge=0)
    root: Decision

    @classmethod
    def parse(cls, data: Mapping[str, Any] | str | bytes) -> Policy:
        try:
            if isinstance(data, str | bytes):
                return cls.model_validate_json(data)
            return cls.model_validate(data)
        except ValidationError as exc:
            raise PolicyError(format_validation_error(exc, "policy")) from None


def load_policy(path: str | Path) -> Policy:
    path = Path(path)
    try:
        return Policy.parse(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PolicyError(f"{path}: no such policy file") from None
    except PolicyError as exc:
        raise PolicyError(f"{path}: {exc}") from None


@dataclass(frozen=True)
class Branch:
    """One leaf of the tree: the outcomes that lead there, their probability, the walk's cost."""

    outcomes: tuple[tuple[NodeId, NodeId, bool], ...]  # (u, v, traversable)
    probability: float
    cost: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "probability": self.probability,
            "cost": self.cost,
            "outcomes": [
                {"edge": [u, v], "state": "traversable" if ok else "blocked"}
                for u, v, ok in self.outcomes
            ],
        }


class _Graph:
    """The instance as lookups: edge by unordered pair, target set."""

    def __init__(self, instance: Instance) -> None:
        self.instance = instance
        self.edges = {frozenset((e.u, e.v)): e for e in instance.edges}
        self.targets = set(instance.targets)

    def edge(self, a: NodeId, b: NodeId, where: str) -> Edge:
        found = self.edges.get(frozenset((a, b)))
        if found is None:
            raise PolicyError(f"{where}: no edge between {a!r} and {b!r} in the instance")
        return found

    def path_cost(self, path: list[NodeId]) -> float:
        return sum(self.edge(a, b, "path").cost for a, b in itertools.pairwise(path))


def branches(
    instance: Instance, policy: Policy, blocking: BlockingModel | None = None
) -> list[Branch]:
    """Every leaf of the policy with its probability and cost. Each attempt's odds are
    conditioned on the outcomes before it, under `blocking` (the instance's own model:
    with scenarios, one dry strait makes the next likelier dry)."""
    graph = _Graph(instance)
    model = blocking or blocking_model(instance)
    bit = {frozenset((e.u, e.v)): 1 << i for i, e in enumerate(instance.stochastic_edges)}
    found: list[Branch] = []

    def visit(
        node: Decision,
        prob: float,
        cost: float,
        outcomes: tuple[Any, ...],
        known: tuple[int, int],
    ) -> None:
        cost += graph.path_cost(node.path)
        if node.attempt is None:
            found.append(Branch(outcomes, prob, cost))
            return
        u, v = node.attempt
        edge = graph.edge(u, v, "attempt")
        assert node.if_traversable is not None and node.if_blocked is not None
        mask = bit.get(frozenset((u, v)), 0)
        open_mask, blocked_mask = known
        p = model.p_blocked(mask.bit_length() - 1, *known) if mask else edge.p_block
        visit(
            node.if_traversable,
            prob * (1 - p),
            cost + edge.cost,
            (*outcomes, (u, v, True)),
            (open_mask | mask, blocked_mask),
        )
        visit(
            node.if_blocked,
            prob * p,
            cost + edge.attempt_cost_blocked,
            (*outcomes, (u, v, False)),
            (open_mask, blocked_mask | mask),
        )

    visit(policy.root, 1.0, 0.0, (), (0, 0))
    return found


@dataclass(frozen=True)
class PolicyStatistics:
    expected_cost: float
    contingencies: int
    depth: int
    branches: list[Branch]

    def as_dict(self) -> dict[str, Any]:
        return {
            "expected_cost": self.expected_cost,
            "contingencies": self.contingencies,
            "depth": self.depth,
            "branches": [b.as_dict() for b in self.branches],
        }


def policy_statistics(instance: Instance, policy: Policy) -> PolicyStatistics:
    """Leaves (contingencies), depth (most attempts on one branch) and every branch's outcome."""
    leaves = branches(instance, policy)
    return PolicyStatistics(
        expected_cost=sum(b.probability * b.cost for b in leaves),
        contingencies=len(leaves),
        depth=max(len(b.outcomes) for b in leaves),
        branches=leaves,
    )


def _reachable(instance: Instance, open_edges: set[frozenset[NodeId]]) -> set[NodeId]:
    adjacency: dict[NodeId, list[NodeId]] = {node.id: [] for node in instance.nodes}
    for e in instance.edges:
        if not e.stochastic or frozenset((e.u, e.v)) in open_edges:
            adjacency[e.u].append(e.v)
            adjacency[e.v].append(e.u)
    seen = {instance.start}
    stack = [instance.start]
    while stack:
        for nxt in adjacency[stack.pop()]:
            if nxt not in seen:
                seen.add(nxt)
                stack.append(nxt)
    return seen


def walk(
    instance: Instance,
    policy: Policy,
    open_edges: set[frozenset[NodeId]],
    *,
    start_node: NodeId | None = None,
    visited: set[NodeId] | None = None,
    known: Mapping[frozenset[NodeId], bool] | None = None,
    budget_m: float | None = None,
) -> float:
    """Replay the policy in the world where exactly `open_edges` (stochastic) are open.

    Raises `PolicyError` at the first step the semantics forbid: an edge not in the instance,
    a stochastic edge used before it is known traversable, an attempt of a known edge, an end
    away from the start or with a reachable target unvisited. Returns the walk's total cost.
    With `budget_m` (a policy planned under a travel budget) targets may be left, but the
    walk must keep within the budget.
    """
    reachable = _reachable(instance, open_edges)
    ((_, cost),) = _leaves(
        instance,
        policy,
        lambda pair: (pair in open_edges,),
        lambda _states: reachable,
        start_node=start_node,
        visited=visited,
        known=known,
        budget_m=budget_m,
    )
    return cost


def _leaves(
    instance: Instance,
    policy: Policy,
    outcomes_of: Callable[[frozenset[NodeId]], tuple[bool, ...]],
    reachable_in: Callable[[dict[frozenset[NodeId], bool]], set[NodeId]],
    *,
    start_node: NodeId | None = None,
    visited: set[NodeId] | None = None,
    known: Mapping[frozenset[NodeId], bool] | None = None,
    budget_m: float | None = None,
) -> Iterator[tuple[dict[frozenset[NodeId], bool], float]]:
    """Follow the policy, at each attempt into the outcomes `outcomes_of` gives (one for a
    walk in a world, both for every branch), checking each step as `walk` documents; yields
    each end's edge states and cost. `reachable_in(states)` is the set of nodes the mission
    must have visited every reachable target of, given what it learnt on the way."""
    graph = _Graph(instance)

    def follow(
        node: Decision | None,
        here: NodeId,
        states: dict[frozenset[NodeId], bool],
        seen: set[NodeId],
        cost: float,
    ) -> Iterator[tuple[dict[frozenset[NodeId], bool], float]]:
        if node is None:
            raise PolicyError("policy tree ended without a final decision")
        if node.path[0] != here:
            raise PolicyError(f"a decision starts at {node.path[0]!r} but the robot is at {here!r}")
        seen.add(here)
        for a, b in itertools.pairwise(node.path):
            edge = graph.edge(a, b, "path")
            pair = frozenset((a, b))
            if edge.stochastic and states.get(pair) is not True:
                raise PolicyError(
                    f"path uses stochastic edge {a!r}-{b!r} before it is known traversable"
                )
            cost += edge.cost
            seen.add(b)
        here = node.path[-1]
        if node.attempt is None:
            if here != instance.start:
                raise PolicyError(f"the mission ends at {here!r}, not at the start")
            if budget_m is not None:
                if cost > budget_m + 1e-6:
                    raise PolicyError(
                        f"the walk sails {cost:.1f} m, over the budget of {budget_m:g} m"
                    )
            else:
                missing = (graph.targets & reachable_in(states)) - seen
                if missing:
                    raise PolicyError(
                        f"the mission ends with reachable targets unvisited: {missing}"
                    )
            yield states, cost
            return
        u, v = node.attempt
        edge = graph.edge(u, v, "attempt")
        pair = frozenset((u, v))
        if not edge.stochastic or pair in states:
            raise PolicyError(f"attempt of {u!r}-{v!r}, which is not an ambiguous edge")
        for is_open in outcomes_of(pair):
            learnt = {**states, pair: is_open}
            if is_open:
                yield from follow(node.if_traversable, v, learnt, set(seen), cost + edge.cost)
            else:
                blocked = cost + edge.attempt_cost_blocked
                yield from follow(node.if_blocked, here, learnt, set(seen), blocked)

    here = instance.start if start_node is None else start_node
    yield from follow(policy.root, here, dict(known or {}), set(visited or ()), 0.0)


@dataclass(frozen=True)
class BranchOutcome:
    """One branch of a policy: what it learnt of each edge it tried (in order), the
    probability of learning exactly that, and its cost. Every world follows one branch."""

    learnt: tuple[tuple[frozenset[NodeId], bool], ...]
    probability: float
    cost: float


def branch_outcomes(
    instance: Instance,
    policy: Policy,
    *,
    blocking: BlockingModel | None = None,
    known: Mapping[frozenset[NodeId], bool] | None = None,
    **walk_args: Any,
) -> Iterator[BranchOutcome]:
    """Walk the policy once per branch, with `walk`'s checks, each branch with its
    probability under `blocking` (the instance's own model by default).

    The same answer as `world_outcomes` summed over the worlds that follow each branch, in
    one walk per contingency rather than one per world: a 20-edge policy has 2**20 worlds
    and about a hundred branches. A branch's end is checked against every world that
    follows it at once: the targets reachable when every edge it never tried is open."""
    model = blocking or blocking_model(instance)
    stochastic = [frozenset((e.u, e.v)) for e in instance.edges if e.stochastic]
    index = {pair: i for i, pair in enumerate(stochastic)}
    known = dict(known or {})
    open_mask = sum(1 << index[p] for p, ok in known.items() if ok and p in index)
    blocked_mask = sum(1 << index[p] for p, ok in known.items() if not ok and p in index)

    def optimistic(states: dict[frozenset[NodeId], bool]) -> set[NodeId]:
        return _reachable(instance, {p for p in stochastic if states.get(p) is not False})

    for states, cost in _leaves(
        instance, policy, lambda _pair: (True, False), optimistic, known=known, **walk_args
    ):
        learnt = tuple((p, ok) for p, ok in states.items() if p not in known)
        probability, opened, shut = 1.0, open_mask, blocked_mask
        for pair, ok in learnt:
            p_blocked = model.p_blocked(index[pair], opened, shut)
            probability *= (1.0 - p_blocked) if ok else p_blocked
            if ok:
                opened |= 1 << index[pair]
            else:
                shut |= 1 << index[pair]
        yield BranchOutcome(learnt, probability, cost)


@dataclass(frozen=True)
class WorldOutcome:
    open_edges: frozenset[frozenset[NodeId]]
    probability: float
    cost: float


def world_outcomes(
    instance: Instance,
    policy: Policy,
    *,
    blocking: BlockingModel | None = None,
    **walk_args: Any,
) -> Iterator[WorldOutcome]:
    """Walk the policy in each of the 2**k worlds (edges already known keep their state),
    each with its probability under `blocking` (the instance's own model by default: its
    scenarios, if any, conditioned on what is known)."""
    known: Mapping[frozenset[NodeId], bool] = walk_args.get("known") or {}
    model = blocking or blocking_model(instance)
    stochastic = [frozenset((e.u, e.v)) for e in instance.edges if e.stochastic]
    open_mask = blocked_mask = 0
    for i, pair in enumerate(stochastic):
        if known.get(pair) is True:
            open_mask |= 1 << i
        elif known.get(pair) is False:
            blocked_mask |= 1 << i
    free = [i for i, pair in enumerate(stochastic) if pair not in known]
    fixed_open = {pair for pair, ok in known.items() if ok}
    worlds, probs = model.world_distribution(
        np.array(free, dtype=np.int64), open_mask, blocked_mask
    )
    # In the order of itertools.product((True, False), ...) over the free edges, as always:
    # every edge open first.
    n = len(free)
    rank = [sum((1 - (w >> j & 1)) << (n - 1 - j) for j in range(n)) for w in worlds.tolist()]
    order = sorted(range(len(rank)), key=rank.__getitem__)
    for world, prob in ((int(worlds[i]), float(probs[i])) for i in order):
        open_edges = fixed_open | {stochastic[i] for j, i in enumerate(free) if world >> j & 1}
        yield WorldOutcome(
            frozenset(open_edges), prob, walk(instance, policy, open_edges, **walk_args)
        )


def dumps(policy: dict[str, Any]) -> str:
    return json.dumps(policy, indent=1)
