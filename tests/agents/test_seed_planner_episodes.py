"""The seed baseline planners run whole crowd-env episodes through the evaluation harness, deterministically.

The fast test plays 2 short episodes (40 steps) per planner twice; the ``slow`` one plays the 20 full
in-distribution episodes of test seed 0 (the issue's acceptance run).
"""

from __future__ import annotations

import warnings

import pytest

from crowdgrid.agents.planners import make_planner, planner_names
from crowdgrid.agents.protocols import RobotPlanner
from crowdgrid.envs.evaluation import evaluate

SEED_PLANNERS = ("lbsgd", "igp", "mgigp", "gp-noncoop", "dwa", "mpc")


def _fingerprint(result):
    return [(r.outcome, r.steps, r.path_length, r.episode_return, r.episode_cost) for r in result.records]


def _run(name, episodes, **config):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # IGP's low-ESS warnings
        return evaluate("crowdgrid/CrowdNav-v0", make_planner(name), episodes, (0,), **config)


def test_registered_as_planners_and_cli_baselines():
    from crowdgrid.policies.cli import _check_policy_arg
    from crowdgrid.policies.evaluate import CROWD_BASELINES, make_baseline

    assert set(SEED_PLANNERS) <= set(planner_names()) & set(CROWD_BASELINES)
    for name in SEED_PLANNERS:
        _check_policy_arg(name, "crowdgrid/CrowdNav-v0")  # accepted by `crowdgrid evaluate`
        assert isinstance(make_baseline(name, "crowdgrid/CrowdNav-v0"), RobotPlanner)


@pytest.mark.parametrize("name", SEED_PLANNERS)
def test_short_episodes_run_and_are_deterministic(name):
    first = _run(name, 2, max_steps=40)
    second = _run(name, 2, max_steps=40)
    assert len(first.records) == 2
    assert _fingerprint(first) == _fingerprint(second)


@pytest.mark.slow
@pytest.mark.parametrize("name", SEED_PLANNERS)
def test_twenty_in_distribution_episodes(name):
    result = _run(name, 20)
    assert len(result.records) == 20
    assert {r.outcome for r in result.records} <= {"success", "collision", "timeout"}
