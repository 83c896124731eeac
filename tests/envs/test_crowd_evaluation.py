"""Evaluation helper: determinism on fixed seeds, outcome bookkeeping, policy kinds, the real crowd env."""

from __future__ import annotations

import importlib.util
from types import SimpleNamespace

import numpy as np
import pytest

from crowdgrid.agents.protocols import WorldView
from crowdgrid.envs.evaluation import PAPER_PROTOCOL, episode_seeds, evaluate


class _LineEnv:
    """A tiny deterministic stand-in for the crowd ParallelEnv (1-D corridor, two static humans).

    The robot starts at x = 0 with its goal at x = goal (drawn from the seed); humans sit at fixed points
    beside the corridor; moving into x < -1 is a collision; reaching the goal is a success.
    """

    def __init__(self, max_steps: int = 20) -> None:
        self.config = SimpleNamespace(dt=0.5, max_steps=max_steps)
        self._rng = np.random.default_rng(0)

    def reset(self, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.goal = float(self._rng.uniform(2.0, 6.0))
        self.pos = np.zeros(2)
        self.vel = np.zeros(2)
        self.n = 0
        self.humans = np.array([[1.0, 0.5], [4.0, -0.7]])
        return {"robot_0": self._obs()}, {"robot_0": {"cost": 0.0}}

    def _obs(self):
        return {
            "robot_node": np.array([[self.pos[0], self.pos[1], 0.3, self.goal, 0.0, 1.0, 0.0]], np.float32)
        }

    def world_view(self) -> WorldView:
        return WorldView(
            self.pos.copy(), self.vel.copy(), 0.3, np.array([self.goal, 0.0]), 1.0,
            self.humans.copy(), np.zeros((2, 2)), np.full(2, 0.3), np.ones(2, bool), self.config.dt,
        )  # fmt: skip

    def step(self, actions):
        a = np.clip(np.asarray(actions["robot_0"], dtype=np.float64), -1.0, 1.0)
        self.vel = a
        self.pos = self.pos + a * self.config.dt
        self.n += 1
        success = abs(self.pos[0] - self.goal) < 0.3
        collision = self.pos[0] < -1.0
        trunc = self.n >= self.config.max_steps and not (success or collision)
        event = "collision" if collision else "success" if success else "timeout" if trunc else "none"
        truth = np.repeat(self.humans[:, None, :], 5, axis=1)
        info = {"cost": 0.1, "event": event, "truth": truth}
        return (
            {"robot_0": self._obs()},
            {"robot_0": 1.0},
            {"robot_0": bool(success or collision)},
            {"robot_0": bool(trunc)},
            {"robot_0": info},
        )


def _toward_goal(obs):
    node = obs["robot_node"][0]
    return np.array([np.sign(node[3] - node[0]), 0.0])


class _Backwards:
    """A RobotPlanner that walks away from the goal (collides at x < -1)."""

    name = "backwards"

    def __init__(self) -> None:
        self.resets: list[int | None] = []

    def reset(self, seed=None):
        self.resets.append(seed)

    def act(self, observation, world):
        return np.array([-1.0, 0.0])


def test_episode_seeds_are_distinct_and_reproducible():
    a = episode_seeds((0, 1), 50)
    assert len(a) == 100 and [s for s, _ in a] == [0] * 50 + [1] * 50
    assert len({e for _, e in a}) == 100
    assert episode_seeds((1,), 3) == [p for p in a if p[0] == 1][:3]  # independent of the other seeds
    with pytest.raises(ValueError, match="episodes"):
        episode_seeds((0,), 0)
    with pytest.raises(ValueError, match="seeds"):
        episode_seeds((-1,), 3)


def test_evaluate_is_deterministic_and_counts_outcomes():
    r1 = evaluate(_LineEnv, _toward_goal, episodes=5, seeds=(3, 4))
    r2 = evaluate(_LineEnv, _toward_goal, episodes=5, seeds=(3, 4))
    assert r1.records == r2.records
    assert len(r1.records) == 10 and r1.test_seeds == (3,) * 5 + (4,) * 5
    assert all(r.outcome == "success" for r in r1.records)
    s = r1.summary
    assert s["SR"].mean == 100.0 and s["CR"].mean == 0.0
    # path length = distance walked to within 0.3 m of the goal, in 0.5 m steps
    for rec in r1.records:
        assert rec.path_length == pytest.approx(0.5 * rec.steps)
        assert rec.episode_return == pytest.approx(rec.steps)
        assert rec.episode_cost == pytest.approx(0.1 * rec.steps)
    # the corridor passes 0.5 m from human 0 at x = 1: intrusions (< 0.6 m) happen and are measured
    assert s["ITR"].n == 10 and s["ITR"].mean > 0 and 0.5 <= s["SD"].mean < 0.6
    assert r1.env_steps == sum(r.steps for r in r1.records)


def test_planner_collisions_timeouts_and_resets():
    planner = _Backwards()
    res = evaluate(_LineEnv, planner, episodes=3, seeds=(0,))
    assert [r.outcome for r in res.records] == ["collision"] * 3
    assert res.policy == "backwards"
    assert planner.resets == [e for _, e in episode_seeds((0,), 3)]
    still = evaluate(_LineEnv(max_steps=7), lambda obs: np.zeros(2), episodes=2, seeds=(0,), name="still")
    assert [(r.outcome, r.steps) for r in still.records] == [("timeout", 7)] * 2
    assert still.summary["NT"].n == 0 and still.summary["NT"].mean == pytest.approx(3.5)
    assert "| still |" in still.table()


def test_bad_arguments():
    with pytest.raises(ValueError, match="protocol"):
        evaluate(_LineEnv, _toward_goal, protocol="mine")
    with pytest.raises(ValueError, match="policy"):
        evaluate(_LineEnv, 42)
    with pytest.raises(ValueError, match="config"):
        evaluate(_LineEnv(), _toward_goal, episodes=1, faithful=True)
    assert PAPER_PROTOCOL["episodes"] * len(PAPER_PROTOCOL["seeds"]) == 1250


@pytest.mark.skipif(
    importlib.util.find_spec("crowdgrid.envs.crowd_nav_v0") is None, reason="crowd env not available"
)
def test_real_env_trivial_policy_is_deterministic():
    def to_goal(obs):
        node = np.asarray(obs["robot_node"], dtype=np.float64).reshape(-1)
        d = node[3:5] - node[0:2]
        return (d / max(np.linalg.norm(d), 1e-9)).astype(np.float32)

    kw = dict(episodes=4, seeds=(7,), max_steps=60)
    a = evaluate("crowdgrid/CrowdNav-v0", to_goal, **kw)
    b = evaluate("crowdgrid/CrowdNav-v0", to_goal, **kw)
    assert a.records == b.records
    # the env's own records (infos["episode_record"]) agree with ones rebuilt here from world_view() + truth
    c = evaluate("crowdgrid/CrowdNav-v0", to_goal, use_env_record=False, **kw)
    for ra, rc in zip(a.records, c.records):
        assert (ra.outcome, ra.steps, ra.intrusion_steps, ra.unsafe) == (
            rc.outcome,
            rc.steps,
            rc.intrusion_steps,
            rc.unsafe,
        )
        np.testing.assert_allclose(
            [ra.path_length, ra.density, ra.episode_return, ra.episode_cost],
            [rc.path_length, rc.density, rc.episode_return, rc.episode_cost],
            rtol=1e-9,
        )
        np.testing.assert_allclose(ra.intrusion_distances, rc.intrusion_distances, rtol=1e-9)
    s = a.summary
    assert s["SR"].mean + s["CR"].mean + s["TR"].mean == pytest.approx(100.0)
    assert s["ITR"].n == 4  # probes present on every step
    for rec in a.records:
        assert rec.steps <= 60 and np.isfinite(rec.path_length)
        assert rec.path_length <= rec.steps * 0.25 * 1.0 + 1e-9  # speed ≤ v_pref = 1 m/s
