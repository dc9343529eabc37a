"""Blocking probabilities learnt from missions: a Beta posterior per passage.

The satellite's estimate `p` of a passage is a prior worth `strength` observations:
Beta(strength * p, strength * (1 - p)). Every attempt a boat makes is one Bernoulli
observation of the passage (blocked or open), so after `b` blocked and `o` open ones the
posterior is Beta(strength * p + b, strength * (1 - p) + o), and plans take its mean. A weak
prior (strength 1 or 2) follows the boats after a few missions; a strong one (20) trusts the
imagery for a season.

A watchdog's *undecided* end (no good fix to time the attempt by) is no observation: the
boat took the blocked branch to be safe, not because it saw the passage shut.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from scipy.stats import beta as beta_distribution

__all__ = [
    "P_MAX",
    "P_MIN",
    "Observation",
    "Posterior",
    "learned_document",
    "season_of",
]

Outcome = Literal["traversable", "blocked"]

P_MIN, P_MAX = 0.001, 0.999
"""A learnt probability stays within these, so that a passage always seen open stays a
passage to attempt (FORMAT: p_block in [0, 1)) rather than turning into a sure edge."""


def season_of(when: dt.datetime, lat: float | None = None) -> str:
    """The meteorological season of a date (Dec-Feb winter in the north), the southern
    hemisphere's when `lat` is below the equator."""
    north = ("winter", "spring", "summer", "autumn")
    index = (when.month % 12) // 3
    if lat is not None and lat < 0:
        index = (index + 2) % 4
    return north[index]


@dataclass(frozen=True)
class Observation:
    """One attempt of a passage by a boat."""

    outcome: Outcome
    observed_at: dt.datetime
    season: str = ""
    execution_id: int | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "outcome": self.outcome,
            "observed_at": self.observed_at.isoformat(),
            "season": self.season,
            "execution_id": self.execution_id,
        }


@dataclass(frozen=True)
class Posterior:
    """Beta(strength * prior + blocked, strength * (1 - prior) + open)."""

    prior: float
    strength: float
    blocked: int = 0
    open: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.prior <= 1:
            raise ValueError(f"prior {self.prior} is not a probability")
        if self.strength <= 0:
            raise ValueError(f"prior strength {self.strength} must be > 0 (pseudo-observations)")

    @property
    def alpha(self) -> float:
        return self.strength * self.prior + self.blocked

    @property
    def beta(self) -> float:
        return self.strength * (1 - self.prior) + self.open

    @property
    def observations(self) -> int:
        return self.blocked + self.open

    @property
    def mean(self) -> float:
        """The posterior blocking probability (what plans use, within P_MIN..P_MAX)."""
        return min(P_MAX, max(P_MIN, self.alpha / (self.alpha + self.beta)))

    def interval(self, level: float = 0.9) -> tuple[float, float]:
        """The central credible interval of the blocking probability."""
        a, b = max(self.alpha, 1e-9), max(self.beta, 1e-9)
        tail = (1 - level) / 2
        return float(beta_distribution.ppf(tail, a, b)), float(
            beta_distribution.ppf(1 - tail, a, b)
        )

    def observe(self, outcome: Outcome) -> Posterior:
        blocked = outcome == "blocked"
        return Posterior(
            self.prior, self.strength, self.blocked + blocked, self.open + (not blocked)
        )

    def after(self, observations: Iterable[Observation]) -> Posterior:
        posterior = self
        for o in observations:
            posterior = posterior.observe(o.outcome)
        return posterior

    def history(self, observations: Sequence[Observation]) -> list[float]:
        """The mean before any observation, then after each, oldest first: how the
        probability moved."""
        posterior, means = self, [self.mean]
        for o in sorted(observations, key=lambda o: o.observed_at):
            posterior = posterior.observe(o.outcome)
            means.append(posterior.mean)
        return means


def learned_document(
    document: Mapping[str, Any],
    evidence: Mapping[tuple[str, str], Sequence[Observation]],
    strength: float,
) -> dict[str, Any]:
    """The instance document with each observed passage's `p_block` replaced by its
    posterior mean.

    `evidence` maps a stochastic edge (its endpoints' ids as strings, either order) to the
    observations that match it. Each learnt edge keeps the satellite's estimate as
    `p_block_satellite` and says how many observations moved it (`observations`); edges
    without evidence are left as they are. An edge already learnt is learnt again from its
    `p_block_satellite`, never from a posterior (no evidence counts twice).
    """
    edges = []
    for edge in document["edges"]:
        p = float(edge.get("p_block_satellite", edge.get("p_block", 0.0)))
        key = (str(edge["u"]), str(edge["v"]))
        seen = evidence.get(key) or evidence.get((key[1], key[0])) or ()
        if p <= 0 or not seen:
            edges.append(dict(edge))
            continue
        posterior = Posterior(p, strength).after(seen)
        edges.append(
            {
                **edge,
                "p_block": round(posterior.mean, 4),
                "p_block_satellite": p,
                "observations": posterior.observations,
            }
        )
    return {**document, "edges": edges}
