"""A simulated season: missions on one lake whose true blocking probabilities differ from
the satellite's, each planned with what the missions before it learnt.

Every mission plans with the posteriors (`learning.learned_document`), sails in a world drawn
from the truth, and adds the outcome of every passage it attempted to the evidence. What it
measures, mission by mission:

- the posterior's error: the mean absolute difference between each passage's posterior
  blocking probability and its true one (the satellite's own error is where it starts);
- the expected travel of that mission's plan under the truth, against the plan made with the
  satellite's estimates alone (no learning) and the plan made knowing the true probabilities
  (what learning can at best reach).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from shared.planning.evaluate import expected_cost_under
from shared.planning.instance import Instance
from shared.planning.learning import Observation, Posterior, learned_document, season_of
from shared.planning.policy import Policy, policy_statistics
from shared.planning.solve import SolveStatus, solve

__all__ = ["SeasonMission", "SeasonResult", "simulate_season", "true_probabilities"]

Key = tuple[str, str]


@dataclass(frozen=True)
class SeasonMission:
    mission: int
    date: dt.date
    attempted: dict[str, str]  # 'u-v' -> outcome
    posterior_error: float
    observed_error: float | None
    """The error over the passages some mission has attempted (None before any)."""
    expected_travel_m: float
    """The mission's plan (made with the posteriors before it) under the truth."""


@dataclass(frozen=True)
class SeasonResult:
    lake: str
    strength: float
    truth: dict[str, float]
    satellite: dict[str, float]
    posterior: dict[str, float]  # after the last mission
    observations: dict[str, int]  # per passage, over the season
    satellite_error: float
    satellite_travel_m: float
    """The plan made with the satellite's estimates alone, under the truth."""
    oracle_travel_m: float
    """The plan made knowing the true probabilities: the least expected travel."""
    missions: list[SeasonMission]

    def summary(self) -> dict[str, Any]:
        last = self.missions[-1]
        return {
            "lake": self.lake,
            "missions": len(self.missions),
            "prior_strength": self.strength,
            "satellite_error": round(self.satellite_error, 4),
            "final_posterior_error": round(last.posterior_error, 4),
            "final_observed_error": None
            if last.observed_error is None
            else round(last.observed_error, 4),
            "passages_observed": sum(1 for k in self.truth if self.observations.get(k)),
            "satellite_travel_m": round(self.satellite_travel_m, 1),
            "oracle_travel_m": round(self.oracle_travel_m, 1),
            "last_mission_travel_m": round(last.expected_travel_m, 1),
            "season_excess_over_oracle_m": round(
                sum(m.expected_travel_m - self.oracle_travel_m for m in self.missions), 1
            ),
            "no_learning_excess_over_oracle_m": round(
                len(self.missions) * (self.satellite_travel_m - self.oracle_travel_m), 1
            ),
        }

    def rows(self) -> list[dict[str, Any]]:
        return [
            {
                "mission": m.mission,
                "date": m.date.isoformat(),
                "attempted": " ".join(f"{k}:{v}" for k, v in m.attempted.items()),
                "posterior_error": round(m.posterior_error, 5),
                "observed_error": None if m.observed_error is None else round(m.observed_error, 5),
                "expected_travel_m": round(m.expected_travel_m, 2),
                "satellite_travel_m": round(self.satellite_travel_m, 2),
                "oracle_travel_m": round(self.oracle_travel_m, 2),
            }
            for m in self.missions
        ]


def _key(u: Any, v: Any) -> str:
    return f"{u}-{v}"


def _pair(name: str) -> Key:
    u, v = name.split("-", 1)
    return u, v


def true_probabilities(instance: Instance, seed: int) -> dict[str, float]:
    """A truth that differs from the satellite: each passage's probability drawn afresh,
    uniformly in [0.05, 0.9], the same for the same seed."""
    rng = np.random.default_rng(seed)
    return {
        _key(e.u, e.v): round(float(rng.uniform(0.05, 0.9)), 3) for e in instance.stochastic_edges
    }


def _with_probabilities(document: Mapping[str, Any], p: Mapping[str, float]) -> Instance:
    edges = [
        {**e, "p_block": p[_key(e["u"], e["v"])]} if _key(e["u"], e["v"]) in p else dict(e)
        for e in document["edges"]
    ]
    return Instance.parse({**document, "edges": edges})


def _plan(document: Mapping[str, Any], time_limit_s: float | None) -> dict[str, Any]:
    solved = solve(dict(document), time_limit_s=time_limit_s)
    if solved.policy is None or solved.status is SolveStatus.INVALID_INPUT:
        raise ValueError(f"the planner returned {solved.status.value}: {solved.message}")
    return solved.policy


def simulate_season(
    instance: Instance,
    truth: Mapping[str, float],
    *,
    missions: int = 20,
    strength: float = 4.0,
    seed: int = 0,
    first_day: dt.date = dt.date(2026, 5, 1),
    days_between: int = 7,
    time_limit_s: float | None = 30.0,
    progress: Callable[[int, int], None] | None = None,
) -> SeasonResult:
    """Sail `missions` missions, one every `days_between` days from `first_day`, learning
    from each; `truth` maps 'u-v' of each stochastic edge to its true probability."""
    if instance.scenarios:
        raise ValueError("a season learns independent passages; this instance has scenarios")
    document = instance.model_dump(mode="json", exclude_none=True)
    names = [_key(e.u, e.v) for e in instance.stochastic_edges]
    missing = sorted(set(names) - set(truth))
    if missing:
        raise ValueError(f"no true probability for the stochastic edges {missing}")
    unknown = sorted(set(truth) - set(names))
    if unknown:
        raise ValueError(f"{unknown} are not stochastic edges of the instance (u-v as listed)")
    satellite = {_key(e.u, e.v): e.p_block for e in instance.stochastic_edges}
    true_instance = _with_probabilities(document, truth)
    oracle = expected_cost_under(
        true_instance, _plan(true_instance.model_dump(mode="json"), time_limit_s)
    )
    satellite_travel = expected_cost_under(true_instance, _plan(document, time_limit_s))

    def error(p: Mapping[str, float], over: list[str] = names) -> float:
        return float(np.mean([abs(p[k] - truth[k]) for k in over]))

    rng = np.random.default_rng(seed)
    evidence: dict[Key, list[Observation]] = {}
    lat = next((n.lat for n in instance.nodes if getattr(n, "lat", None) is not None), None)
    sailed: list[SeasonMission] = []
    for m in range(missions):
        day = first_day + dt.timedelta(days=m * days_between)
        learned = learned_document(document, evidence, strength)
        policy = _plan(learned, time_limit_s)
        travel = expected_cost_under(true_instance, policy)
        # The world of the day, drawn from the truth; the boat learns what it attempts.
        world_open = {k: bool(rng.random() >= truth[k]) for k in names}
        attempted = _attempts(true_instance, policy, world_open)
        when = dt.datetime.combine(day, dt.time(10), tzinfo=dt.UTC)
        for k, ok in attempted.items():
            u, v = k.split("-", 1)
            evidence.setdefault((u, v), []).append(
                Observation("traversable" if ok else "blocked", when, season_of(when, lat))
            )
        after = _posteriors(satellite, evidence, strength)
        observed = [k for k in names if evidence.get(_pair(k))]
        sailed.append(
            SeasonMission(
                mission=m + 1,
                date=day,
                attempted={k: "open" if ok else "blocked" for k, ok in attempted.items()},
                posterior_error=error(after),
                observed_error=error(after, observed) if observed else None,
                expected_travel_m=travel,
            )
        )
        if progress is not None:
            progress(m + 1, missions)
    return SeasonResult(
        lake=str(getattr(instance, "name", "") or "lake"),
        strength=strength,
        truth=dict(truth),
        satellite=satellite,
        posterior=_posteriors(satellite, evidence, strength),
        observations={k: len(evidence.get(_pair(k), ())) for k in names},
        satellite_error=error(satellite),
        satellite_travel_m=satellite_travel,
        oracle_travel_m=oracle,
        missions=sailed,
    )


def _posteriors(
    satellite: Mapping[str, float], evidence: Mapping[Key, list[Observation]], strength: float
) -> dict[str, float]:
    out = {}
    for k, p in satellite.items():
        u, v = k.split("-", 1)
        out[k] = Posterior(p, strength).after(evidence.get((u, v), ())).mean
    return out


def _attempts(
    instance: Instance, policy: dict[str, Any], world_open: Mapping[str, bool]
) -> dict[str, bool]:
    """The passages the policy attempts in a world, with their outcomes: the branch whose
    outcomes the world agrees with."""
    name = {frozenset((str(e.u), str(e.v))): _key(e.u, e.v) for e in instance.stochastic_edges}
    stats = policy_statistics(instance, Policy.model_validate(policy))
    for branch in stats.branches:  # an attempt names its edge in the direction it is tried
        outcomes = {name[frozenset((str(u), str(v)))]: ok for u, v, ok in branch.outcomes}
        if all(world_open[k] == ok for k, ok in outcomes.items()):
            return outcomes
    raise AssertionError("every world follows one branch of a policy")
