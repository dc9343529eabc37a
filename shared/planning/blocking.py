"""Blocking models: how likely each stochastic edge is blocked, given what is known.

The planner asks only through `BlockingModel`, with the information vector (the masks of
edges found open and found blocked), so any model that answers these two questions can be
planned for exactly:

- `IndependentBlocking`: each edge on its own, with its `p_block` (the exchange format's
  semantics);
- `ScenarioBlocking`: a few latent environment states (low water, a strong wind), each with a
  prior weight and its own blocking probability per edge, edges independent within a
  scenario. Learning that one strait is dry makes the low-water scenario, and so its other dry
  straits, likelier: every answer is conditioned on what has been observed.

`blocking_model(instance)` is the instance's own model: its `scenarios` block when it has one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from shared.planning.instance import Instance

__all__ = ["BlockingModel", "IndependentBlocking", "ScenarioBlocking", "blocking_model"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class BlockingModel(Protocol):
    """How likely each edge is blocked, given what is known.

    The search asks only through this interface, so that correlated blocking (wind or water
    level shared by several edges) can replace the independent model without changing it.
    """

    def p_blocked(self, edge: int, open_mask: int, blocked_mask: int) -> float:
        """Probability that ambiguous `edge` is blocked given the information vector."""
        ...

    def world_distribution(
        self, edges: IntArray, open_mask: int, blocked_mask: int
    ) -> tuple[IntArray, FloatArray]:
        """Joint outcomes of `edges` consistent with the information vector.

        Returns (world indices, probabilities): world index bit `j` set means `edges[j]` open.
        """
        ...


def _worlds(
    edges: IntArray, open_mask: int, blocked_mask: int, p_block: FloatArray
) -> tuple[IntArray, IntArray, FloatArray]:
    """All joint outcomes of `edges`, which of them agree with what is known, and their
    probability under each row of `p_block` (S, k): edges independent within a row."""
    worlds = np.arange(1 << len(edges), dtype=np.int64)
    keep = np.ones(len(worlds), dtype=bool)
    probs = np.ones((len(p_block), len(worlds)))
    for j, edge in enumerate(edges):
        is_open = ((worlds >> j) & 1).astype(bool)
        if open_mask >> int(edge) & 1:
            keep &= is_open
        elif blocked_mask >> int(edge) & 1:
            keep &= ~is_open
        else:
            p = p_block[:, int(edge), None]
            probs *= np.where(is_open[None, :], 1.0 - p, p)
    return worlds, np.flatnonzero(keep), probs


@dataclass(frozen=True)
class IndependentBlocking:
    """Every stochastic edge is blocked independently with its own `p_block`."""

    p_block: tuple[float, ...]

    def p_blocked(self, edge: int, open_mask: int, blocked_mask: int) -> float:
        return self.p_block[edge]

    def world_distribution(
        self, edges: IntArray, open_mask: int, blocked_mask: int
    ) -> tuple[IntArray, FloatArray]:
        table = np.asarray(self.p_block, dtype=np.float64)[None, :]
        worlds, keep, probs = _worlds(edges, open_mask, blocked_mask, table)
        return worlds[keep], probs[0, keep]


@dataclass(frozen=True)
class ScenarioBlocking:
    """A mixture of scenarios: prior `weights` (S,) and blocking probabilities `p_block`
    (S, k); edges are independent within a scenario, correlated through it."""

    names: tuple[str, ...]
    weights: FloatArray
    p_block: FloatArray
    _posteriors: dict[tuple[int, int], FloatArray] = field(
        default_factory=dict, compare=False, repr=False
    )

    def __post_init__(self) -> None:
        if self.p_block.ndim != 2 or self.p_block.shape[0] != len(self.weights):
            raise ValueError("p_block must be (scenarios, edges), one row per weight")
        if not np.isclose(self.weights.sum(), 1.0, atol=1e-6):
            raise ValueError(f"scenario weights sum to {self.weights.sum():g}, not 1")

    @property
    def marginal(self) -> FloatArray:
        """Each edge's prior blocking probability: what an independent model would use."""
        marginal: FloatArray = self.weights @ self.p_block
        return marginal

    def posterior(self, open_mask: int, blocked_mask: int) -> FloatArray:
        """P(scenario | the edges found open and found blocked)."""
        key = (open_mask, blocked_mask)
        found = self._posteriors.get(key)
        if found is None:
            likelihood = np.ones(len(self.weights))
            for e in range(self.p_block.shape[1]):
                if open_mask >> e & 1:
                    likelihood = likelihood * (1.0 - self.p_block[:, e])
                elif blocked_mask >> e & 1:
                    likelihood = likelihood * self.p_block[:, e]
            joint = self.weights * likelihood
            found = joint / joint.sum()
            self._posteriors[key] = found
        return found

    def p_blocked(self, edge: int, open_mask: int, blocked_mask: int) -> float:
        return float(self.posterior(open_mask, blocked_mask) @ self.p_block[:, edge])

    def world_distribution(
        self, edges: IntArray, open_mask: int, blocked_mask: int
    ) -> tuple[IntArray, FloatArray]:
        # P(world | known) = sum over scenarios of P(s | known) P(world | s): within a
        # scenario the ambiguous edges are independent; the known ones agree by `keep`.
        worlds, keep, per_scenario = _worlds(edges, open_mask, blocked_mask, self.p_block)
        probs = self.posterior(open_mask, blocked_mask) @ per_scenario
        return worlds[keep], probs[keep]


def blocking_model(instance: Instance) -> IndependentBlocking | ScenarioBlocking:
    """The model an instance states: its scenarios when it has them, else independent edges."""
    stochastic = instance.stochastic_edges
    if not instance.scenarios:
        return IndependentBlocking(tuple(e.p_block for e in stochastic))
    column = {frozenset((e.u, e.v)): j for j, e in enumerate(stochastic)}
    table = np.array([[e.p_block for e in stochastic] for _ in instance.scenarios], dtype=float)
    for s, scenario in enumerate(instance.scenarios):
        for listed in scenario.p_block:
            table[s, column[frozenset((listed.u, listed.v))]] = listed.p_block
    return ScenarioBlocking(
        names=tuple(s.name for s in instance.scenarios),
        weights=np.array([s.weight for s in instance.scenarios], dtype=float),
        p_block=table.reshape(len(instance.scenarios), len(stochastic)),
    )
