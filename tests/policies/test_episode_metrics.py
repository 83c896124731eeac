"""EpisodeCostCallback on real final infos of both env families (grid: ``collisions`` count; crowd:
``collision`` outcome), through the VectorEnv + ``DictInfoToList`` path RLlib uses and the gymnasium shell."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.wrappers.vector import DictInfoToList


def _run_callback(infos: list[dict]) -> dict[str, float]:
    from ray.rllib.env.single_agent_episode import SingleAgentEpisode
    from ray.rllib.utils.metrics.metrics_logger import MetricsLogger

    from crowdgrid.policies.ppo_lag import EpisodeCostCallback

    ep = SingleAgentEpisode()
    ep.add_env_reset(observation=0, infos=infos[0])
    for i, info in enumerate(infos[1:]):
        last = i == len(infos) - 2
        ep.add_env_step(observation=0, action=0, reward=0.0, infos=info, terminated=last)
    logger = MetricsLogger()
    EpisodeCostCallback().on_episode_end(episode=ep, metrics_logger=logger)
    compiled = logger.compile()
    return {k: float(v) for k, v in compiled.items() if k.startswith("episode_")}


def _vector_episode(env, actions_fn, max_steps: int = 500) -> list[dict]:
    """Infos of sub-env 0's first episode (reset info first)."""
    obs, infos = env.reset(seed=3)
    trace = [infos[0]]
    for _ in range(max_steps):
        obs, _, term, trunc, infos = env.step(actions_fn(obs))
        trace.append(infos[0])
        if term[0] or trunc[0]:
            return trace
    raise AssertionError("episode did not end")


def test_grid_vector_episode_reports_collision_count_and_illegal():
    from crowdgrid.gridworld.vector import ConstructionSiteVectorEnv

    env = DictInfoToList(ConstructionSiteVectorEnv(2, p_h=0.0, max_steps=40))
    rng = np.random.default_rng(0)
    # random (unmasked) actions: collisions with the human and masked moves both happen
    found = False
    for _ in range(30):
        trace = _vector_episode(env, lambda obs: rng.integers(0, 5, size=2))
        steps_collided = sum(bool(i.get("collision", False)) for i in trace[1:])
        steps_masked = sum(bool(i.get("masked_move", False)) for i in trace[1:])
        got = _run_callback(trace)
        assert got["episode_collisions"] == steps_collided  # the episode count, not the last step's flag
        assert got["episode_masked_moves"] == steps_masked
        assert got["episode_illegal"] == steps_collided + steps_masked
        assert got["episode_success"] == float(trace[-1]["episode"]["success"])
        assert got["episode_cost"] == pytest.approx(sum(float(i["cost"]) for i in trace[1:]))
        found = found or (steps_collided > 0 and not trace[-1].get("collision", False))
    assert found, "no episode with a collision before its last step (the case the last-step flag gets wrong)"


@pytest.mark.parametrize("toward_humans", [True, False])
def test_crowd_vector_episode_reports_collision_outcome(toward_humans):
    from crowdgrid.envs.vector import CrowdNavVectorEnv

    env = DictInfoToList(CrowdNavVectorEnv(2, max_steps=40))
    # +x drives into the crowd (collision); zero velocity waits (timeout)
    action = np.array([1.0, 0.0]) if toward_humans else np.zeros(2)
    trace = _vector_episode(env, lambda obs: np.tile(action, (2, 1)))
    got = _run_callback(trace)
    assert got["episode_collisions"] == float(trace[-1]["episode"]["collision"])
    assert got["episode_success"] == float(trace[-1]["episode"]["success"])
    assert "episode_illegal" not in got and "episode_masked_moves" not in got
    if toward_humans:
        assert trace[-1]["event"] == "collision" and got["episode_collisions"] == 1.0
    else:
        assert got["episode_collisions"] == 0.0


def test_crowd_gymnasium_shell_reports_collision_from_the_episode_record():
    from crowdgrid.envs.single_agent import CrowdNavEnv

    env = CrowdNavEnv(max_steps=40)
    _, info = env.reset(seed=3)
    trace = [info]
    for _ in range(40):
        _, _, term, trunc, info = env.step(np.array([1.0, 0.0], np.float32))
        trace.append(info)
        if term or trunc:
            break
    assert trace[-1]["episode"]["collision"], "driving +x into the crowd should collide"
    got = _run_callback(trace)
    assert got["episode_collisions"] == 1.0 and got["episode_success"] == 0.0
