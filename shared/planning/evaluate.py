"""Every method on one instance, evaluated exactly over all worlds: expected cost and regret.

Expected regret against the privileged planner is E[cost of method - cost of privileged] over
the worlds, which is the difference of the two expected costs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from shared.planning.baselines import BASELINES, privileged_expected_cost
from shared.planning.blocking import ScenarioBlocking, blocking_model
from shared.planning.instance import Instance
from shared.planning.model import State, TreeBuilder
from shared.planning.policy import Policy, world_outcomes
from shared.planning.problem import Problem
from shared.planning.solve import SolveResult, SolveStatus, solve

__all__ = ["METHODS", "Comparison", "MethodResult", "compare"]

METHODS = ("pcctp", *BASELINES)


@dataclass(frozen=True)
class MethodResult:
    expected_cost: float
    expected_regret: float
    seconds: float
    policy: dict[str, Any]

    @property
    def relative_regret(self) -> float:
        cost = self.expected_cost - self.expected_regret
        return self.expected_regret / cost if cost > 0 else 0.0


@dataclass(frozen=True)
class Comparison:
    privileged_expected_cost: float
    methods: dict[str, MethodResult]
    status: SolveStatus
    solved: SolveResult
    """PCCTP-AO*'s own result: its policy, lower bound and search statistics."""

    def summary(self) -> dict[str, Any]:
        return {
            "status": self.status.value,
            "privileged": {"expected_cost": self.privileged_expected_cost},
            **{
                name: {
                    "expected_cost": r.expected_cost,
                    "expected_regret": r.expected_regret,
                    "relative_regret": r.relative_regret,
                    "seconds": round(r.seconds, 6),
                    # The plan that ignores the correlation, for the policy page to set
                    # beside this one: where the two plans part.
                    **({"policy": r.policy} if name == INDEPENDENT else {}),
                }
                for name, r in self.methods.items()
            },
        }


def compare(instance: Instance, *, time_limit_s: float | None = None) -> Comparison:
    """Solve with PCCTP-AO* and run every baseline; all costs are exact expectations."""
    problem = Problem(instance)
    root = State(problem.pos_of[problem.start], 0, 0, 0)
    privileged = privileged_expected_cost(problem, root)
    results: dict[str, MethodResult] = {}
    began = time.perf_counter()
    solved = solve(instance, time_limit_s=time_limit_s)
    if solved.policy is None or solved.expected_cost is None:
        raise RuntimeError(f"the planner returned {solved.status.value}: {solved.message}")
    results["pcctp"] = MethodResult(
        solved.expected_cost,
        solved.expected_cost - privileged,
        time.perf_counter() - began,
        solved.policy,
    )
    for name, factory in BASELINES.items():
        began = time.perf_counter()
        tree, cost = TreeBuilder(problem, factory(problem, root)).build(root)
        results[name] = MethodResult(
            cost,
            cost - privileged,
            time.perf_counter() - began,
            {"expected_cost": cost, "root": tree},
        )
    if instance.scenarios:
        results[INDEPENDENT] = _independent_planner(instance, privileged, time_limit_s)
    return Comparison(privileged, results, solved.status, solved)


INDEPENDENT = "pcctp_independent"
"""PCCTP-AO* planning as if the edges were independent (with the scenarios' marginals),
judged under the scenarios: what ignoring the correlation costs."""


def independent_instance(instance: Instance) -> Instance:
    """The instance as an independent-edge planner sees it: each edge with its marginal."""
    model = blocking_model(instance)
    marginal = model.marginal if isinstance(model, ScenarioBlocking) else None
    edges, k = [], 0
    for edge in instance.edges:
        document = edge.model_dump(mode="json", exclude_none=True)
        if edge.stochastic and marginal is not None:
            document["p_block"] = float(marginal[k])
        k += edge.stochastic
        edges.append(document)
    plain = instance.model_dump(mode="json", exclude_none=True)
    plain.pop("scenarios", None)
    return Instance.parse({**plain, "edges": edges})


def expected_cost_under(instance: Instance, policy: dict[str, Any]) -> float:
    """A policy's expected cost under the instance's own model, walked in every world."""
    tree = Policy.model_validate(policy)
    return sum(o.probability * o.cost for o in world_outcomes(instance, tree))


def _independent_planner(
    instance: Instance, privileged: float, time_limit_s: float | None
) -> MethodResult:
    began = time.perf_counter()
    solved = solve(independent_instance(instance), time_limit_s=time_limit_s)
    if solved.policy is None:
        raise RuntimeError(f"the independent planner returned {solved.status.value}")
    cost = expected_cost_under(instance, solved.policy)
    return MethodResult(cost, cost - privileged, time.perf_counter() - began, solved.policy)


def study_row(document: dict[str, Any], time_limit_s: float | None = None) -> dict[str, Any]:
    """One instance of a batch study, every method evaluated exactly: a flat table row."""
    instance = Instance.parse(document)
    result = compare(instance, time_limit_s=time_limit_s)
    row: dict[str, Any] = {
        "name": str(getattr(instance, "name", "") or ""),
        "targets": len(instance.targets),
        "stochastic_edges": len(instance.stochastic_edges),
        "status": result.status.value,
        "privileged": result.privileged_expected_cost,
    }
    for method in (*METHODS, INDEPENDENT):
        if method not in result.methods:
            continue
        r = result.methods[method]
        row[f"{method}_cost"] = r.expected_cost
        row[f"{method}_regret"] = r.relative_regret
        row[f"{method}_seconds"] = r.seconds
    return row


def study_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean relative regret per method, overall and by number of targets."""
    by_targets: dict[int, list[dict[str, Any]]] = {}
    for row in rows:
        by_targets.setdefault(int(row["targets"]), []).append(row)
    return {
        "instances": len(rows),
        "exact": sum(r["status"] == "exact" for r in rows),
        **{
            f"{m}_mean_regret": sum(r[f"{m}_regret"] for r in rows) / max(1, len(rows))
            for m in (*METHODS, INDEPENDENT)
            if all(f"{m}_regret" in r for r in rows) and rows
        },
        "mean_regret_by_targets": {
            str(t): {m: sum(r[f"{m}_regret"] for r in group) / len(group) for m in METHODS}
            for t, group in sorted(by_targets.items())
        },
        "pcctp_seconds_mean": sum(r["pcctp_seconds"] for r in rows) / max(1, len(rows)),
    }


__all__ += [
    "INDEPENDENT",
    "expected_cost_under",
    "independent_instance",
    "study_row",
    "study_summary",
]
