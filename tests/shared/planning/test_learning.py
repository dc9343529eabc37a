"""Beta posteriors of blocking probabilities, and a season of missions learning them."""

from __future__ import annotations

import datetime as dt
from typing import Any

import pytest
from scipy import integrate
from scipy.stats import beta

from shared.planning.instance import Instance, load_instance
from shared.planning.learning import P_MIN, Observation, Posterior, learned_document, season_of
from shared.planning.season import simulate_season, true_probabilities
from voyageur.console import example_instance_path

DAY = dt.datetime(2026, 6, 1, tzinfo=dt.UTC)


def seen(*outcomes: str) -> list[Observation]:
    return [
        Observation("blocked" if o == "b" else "traversable", DAY + dt.timedelta(days=i))
        for i, o in enumerate(outcomes)
    ]


@pytest.mark.parametrize(
    ("p", "strength", "outcomes"), [(0.2, 4, "bbo"), (0.7, 1, "ooooo"), (0.05, 20, "b")]
)
def test_the_posterior_mean_is_bayes_rule_on_the_satellites_prior(p, strength, outcomes):
    """Against the update done by numerical integration: prior density times likelihood."""
    b, o = outcomes.count("b"), outcomes.count("o")
    prior = beta(strength * p, strength * (1 - p)).pdf
    evidence = integrate.quad(lambda q: prior(q) * q**b * (1 - q) ** o, 0, 1)[0]
    mean = integrate.quad(lambda q: q * prior(q) * q**b * (1 - q) ** o, 0, 1)[0] / evidence
    posterior = Posterior(p, strength).after(seen(*outcomes))
    assert posterior.mean == pytest.approx(mean, rel=1e-6)
    lo, hi = posterior.interval(0.9)
    assert lo < posterior.mean < hi


def test_the_history_moves_from_the_prior_observation_by_observation_oldest_first():
    late, early = seen("b", "o")  # the blocked one is a day older
    history = Posterior(0.5, 2).history([early, late])  # given newest first
    assert history == pytest.approx([0.5, 2 / 3, 0.5])


def test_a_passage_always_seen_open_stays_one_to_attempt():
    assert Posterior(0.01, 1).after(seen(*"o" * 5000)).mean == P_MIN


def test_a_prior_must_be_a_probability_and_carry_weight():
    with pytest.raises(ValueError, match="must be > 0"):
        Posterior(0.2, 0)
    with pytest.raises(ValueError, match="not a probability"):
        Posterior(1.5, 4)


def test_seasons_follow_the_hemisphere():
    january = dt.datetime(2026, 1, 15, tzinfo=dt.UTC)
    assert season_of(january) == "winter"
    assert season_of(january, lat=-33.9) == "summer"
    assert season_of(dt.datetime(2026, 10, 1), lat=46.2) == "autumn"


def test_a_learnt_document_keeps_the_satellite_and_never_counts_evidence_twice():
    document: dict[str, Any] = {
        "nodes": [{"id": 0}, {"id": 1}, {"id": 2}],
        "edges": [
            {"u": 0, "v": 1, "cost": 1.0, "p_block": 0.2},
            {"u": 1, "v": 2, "cost": 1.0, "p_block": 0.4},
            {"u": 0, "v": 2, "cost": 5.0},
        ],
        "start": 0,
        "targets": [1],
    }
    evidence = {("1", "0"): seen("b", "b")}  # keyed in the other direction
    once = learned_document(document, evidence, strength=4)
    first = once["edges"][0]
    assert first["p_block"] == round((4 * 0.2 + 2) / 6, 4)
    assert first["p_block_satellite"] == 0.2 and first["observations"] == 2
    assert once["edges"][1] == document["edges"][1]  # no evidence: as the satellite said
    assert learned_document(once, evidence, strength=4) == once
    Instance.parse(once)  # still an instance (extra keys are allowed)


def test_a_season_never_beats_the_plan_that_knows_the_truth_and_learns_what_it_tries():
    lake = load_instance(example_instance_path())
    truth = true_probabilities(lake, seed=1)
    result = simulate_season(lake, truth, missions=25, strength=1.0, seed=3)
    for m in result.missions:
        # The plan knowing the true probabilities is optimal under them.
        assert m.expected_travel_m >= result.oracle_travel_m - 1e-6
    assert result.satellite_travel_m > result.oracle_travel_m  # the satellite misleads here
    last = result.missions[-1]
    assert last.observed_error is not None and last.observed_error < result.satellite_error
    tried = [k for k, n in result.observations.items() if n]
    assert tried and all(result.posterior[k] != result.satellite[k] for k in tried)
    untried = [k for k, n in result.observations.items() if not n]
    assert all(result.posterior[k] == result.satellite[k] for k in untried)


def test_a_season_whose_satellite_is_right_sails_as_the_truth_would():
    lake = load_instance(example_instance_path())
    truth = {f"{e.u}-{e.v}": e.p_block for e in lake.stochastic_edges}
    result = simulate_season(lake, truth, missions=2)
    assert result.satellite_travel_m == pytest.approx(result.oracle_travel_m)


def test_a_season_names_a_truth_that_does_not_fit_the_lake():
    lake = load_instance(example_instance_path())
    truth = true_probabilities(lake, seed=1)
    with pytest.raises(ValueError, match=r"no true probability for the stochastic edges \['2-7'\]"):
        simulate_season(lake, {k: v for k, v in truth.items() if k != "2-7"}, missions=1)
    with pytest.raises(ValueError, match=r"\['0-99'\] are not stochastic edges"):
        simulate_season(lake, {**truth, "0-99": 0.5}, missions=1)
