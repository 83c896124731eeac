"""The seed's clipped value loss and J_c window: formulas on hand-built numbers, then in the learners."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from crowdgrid.policies.lagrange import EpisodeCostSums, EpisodeCostWindow

# --- J_c over the last N finished episodes (numpy only) ---


def test_cost_window_is_the_last_n_finished_episodes_across_batches():
    w = EpisodeCostWindow(3)
    assert w.mean() is None
    # batch 1: episode a finishes in one chunk, b is cut at the fragment boundary
    assert w.add("a", 1.0, done=True) == 1.0
    assert w.add("b", 2.0, done=False) is None
    assert w.mean() == pytest.approx(1.0)  # b is still running: not in J_c
    # batch 2: b ends (its two chunks sum), c and d finish
    assert w.add("b", 0.5, done=True) == pytest.approx(2.5)
    w.add("c", 4.0, done=True)
    assert w.mean() == pytest.approx((1.0 + 2.5 + 4.0) / 3)
    w.add("d", 0.0, done=True)  # the oldest (a) leaves the window
    assert list(w.finished) == [2.5, 4.0, 0.0]
    assert w.mean() == pytest.approx(6.5 / 3)
    restored = EpisodeCostWindow(3)
    restored.set_state(w.get_state())
    assert restored.mean() == pytest.approx(w.mean())
    with pytest.raises(ValueError, match="cost_window"):
        EpisodeCostWindow(0)


def test_cost_window_on_a_long_known_stream():
    rng = np.random.default_rng(0)
    w = EpisodeCostWindow(32)
    totals = []
    running = {}
    for step in range(2000):  # 2,000 chunks of 50 interleaved episodes, random cuts
        eid = int(rng.integers(50))
        cost = float(rng.exponential())
        done = bool(rng.random() < 0.3)
        running[eid] = running.get(eid, 0.0) + cost
        w.add(eid, cost, done)
        if done:
            totals.append(running.pop(eid))
        if totals:
            assert w.mean() == pytest.approx(np.mean(totals[-32:]), rel=1e-9), step


def test_episode_cost_sums_add_chunks_and_forget_finished_episodes():
    sums = EpisodeCostSums()
    assert sums.add("a", 1.0, done=False) is None and len(sums) == 1
    assert sums.add("b", 2.0, done=True) == pytest.approx(2.0)  # one chunk: its own total
    assert sums.add("a", 0.25, done=False) is None
    assert sums.add("a", 0.5, done=True) == pytest.approx(1.75) and len(sums) == 0
    assert sums.add("a", 3.0, done=True) == pytest.approx(3.0)  # a finished id starts again from 0
    sums.add("c", 1.0, done=False)
    sums.clear()
    assert len(sums) == 0 and sums.add("c", 1.0, done=True) == pytest.approx(1.0)


def test_ppo_lag_sums_chunks_into_finished_episode_costs():
    """``PPOLag._finished_episode_costs``: each chunk's costs (``infos[1:]``) join its episode; only the
    episodes that ended in a batch come out, in chunk order, and a running one carries to the next batch."""
    pytest.importorskip("ray.rllib")
    from types import SimpleNamespace

    from crowdgrid.policies.ppo_lag import PPOLag

    class Chunk:
        def __init__(self, id_, costs, done):
            self.id_, self.is_done = id_, done
            self._infos = [{}] + [{"cost": c} for c in costs]

        def get_infos(self):
            return self._infos

    algo = SimpleNamespace(config=SimpleNamespace(learner_config_dict={"cost_key": "cost"}))
    batch1 = [Chunk("a", [1.0, 0.5], False), Chunk("b", [2.0], True)]
    assert PPOLag._finished_episode_costs(algo, batch1) == pytest.approx([2.0])
    batch2 = [Chunk("c", [0.0], True), Chunk("a", [0.25], True)]
    assert PPOLag._finished_episode_costs(algo, batch2) == pytest.approx([0.0, 1.75])
    assert len(algo._running_costs) == 0


# --- clipped value loss ---


def test_clipped_value_loss_matches_the_seed_formula():
    torch = pytest.importorskip("torch")
    from crowdgrid.policies.ppo_loss import clipped_value_loss

    v_old = torch.tensor([0.0, 0.0, 0.0, 1.0])
    v = torch.tensor([0.05, 0.5, -0.5, 1.0], requires_grad=True)
    r = torch.tensor([1.0, 1.0, 1.0, 3.0])
    loss = clipped_value_loss(v, v_old, r, 0.1)
    # by hand: clipped value = v_old + clip(v - v_old, ±0.1)
    want = [max((0.05 - 1) ** 2, (0.05 - 1) ** 2), max(0.25, 0.81), max(2.25, 1.21), 4.0]
    np.testing.assert_allclose(loss.detach().numpy(), want, rtol=1e-6)
    loss.sum().backward()
    # sample 2 moved past the clip towards the target: the clipped term is larger and has no gradient
    assert v.grad[1].item() == 0.0
    # sample 3 moved away from the target: the unclipped term binds and pulls it back
    assert v.grad[2].item() == pytest.approx(2 * (-0.5 - 1.0))


@pytest.fixture(scope="module")
def clipped_setup():
    pytest.importorskip("ray.rllib")
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
    from tiny_grid import tiny_config

    cfg = tiny_config(
        cost_limit=1.0, lambda_init=0.5, lagrange_lr=0.1, lambda_optimizer="sgd", value_clip=0.2
    )
    return SingleAgentEnvRunner(config=cfg), cfg


def test_old_values_are_the_sampling_time_values(clipped_setup):
    import torch
    from ray.rllib.core import DEFAULT_MODULE_ID
    from ray.rllib.evaluation.postprocessing import Postprocessing

    from crowdgrid.policies.ppo_loss import OLD_VALUES

    runner, cfg = clipped_setup
    learner = cfg.build_learner(spaces=runner.get_spaces())
    episodes = runner.sample(num_timesteps=60)
    batch = learner._learner_connector(
        rl_module=learner.module,
        batch={},
        episodes=copy.deepcopy(episodes),
        shared_data={},
        metrics=learner.metrics,
    )[DEFAULT_MODULE_ID]
    assert OLD_VALUES in batch
    assert batch[OLD_VALUES].shape == batch[Postprocessing.VALUE_TARGETS].shape
    with torch.no_grad():
        direct = learner.module[DEFAULT_MODULE_ID].compute_values(batch)
    np.testing.assert_allclose(batch[OLD_VALUES].numpy(), direct.numpy(), rtol=1e-5, atol=1e-6)


def test_learner_uses_the_clipped_value_loss_and_the_episode_window(clipped_setup):
    from ray.rllib.core import ALL_MODULES, DEFAULT_MODULE_ID
    from ray.rllib.utils.metrics.metrics_logger import MetricsLogger

    import crowdgrid.policies.ppo_loss as ppo_loss
    from crowdgrid.policies.ppo_lag import FINISHED_EPISODE_COSTS

    runner, cfg = clipped_setup
    learner = cfg.build_learner(spaces=runner.get_spaces())
    calls = []
    real = ppo_loss.clipped_value_loss

    def spy(*args, **kwargs):
        calls.append(kwargs.get("clip", args[3]))
        return real(*args, **kwargs)

    ppo_loss.clipped_value_loss = spy
    try:
        res = learner.update(
            episodes=runner.sample(num_timesteps=200),
            timesteps={"num_env_steps_sampled_lifetime": 200, FINISHED_EPISODE_COSTS: [3.0, 1.0]},
            num_epochs=1,
            minibatch_size=100,
        )
        out = MetricsLogger.peek_results(res)
        assert calls and all(c == pytest.approx(0.2) for c in calls)
        assert out[ALL_MODULES]["cost_window_mean"] == pytest.approx(2.0)
        assert learner.lagrange.value == pytest.approx(0.5 + 0.1 * (2.0 - 1.0))
        assert np.isfinite(out[DEFAULT_MODULE_ID]["vf_loss"])
        # the next update's J_c still holds the earlier episodes (window 32, not one iteration)
        res = learner.update(
            episodes=runner.sample(num_timesteps=200),
            timesteps={"num_env_steps_sampled_lifetime": 400, FINISHED_EPISODE_COSTS: [5.0]},
            num_epochs=1,
            minibatch_size=100,
        )
        assert MetricsLogger.peek_results(res)[ALL_MODULES]["cost_window_mean"] == pytest.approx(3.0)
        state = learner.get_state()
        assert state["cost_window"]["finished"] == [3.0, 1.0, 5.0]
    finally:
        ppo_loss.clipped_value_loss = real


def test_crowd_actor_init_gives_the_seed_initial_action_scale():
    torch = pytest.importorskip("torch")
    pytest.importorskip("ray.rllib")
    from crowdgrid.envs.vector import CrowdNavVectorEnv
    from crowdgrid.policies.crowd_module import CrowdAttentionGRUModule

    env = CrowdNavVectorEnv(num_envs=1)
    spaces = dict(observation_space=env.single_observation_space, action_space=env.single_action_space)
    base = {"embed_dim": 16, "gru_hidden": 16, "head_hiddens": [16]}
    torch.manual_seed(0)
    seed = CrowdAttentionGRUModule(**spaces, model_config={**base, "actor_init": "seed"})
    torch.manual_seed(0)
    small = CrowdAttentionGRUModule(**spaces, model_config={**base, "actor_init": "small"})
    w = seed.actor[-1].weight.detach()
    np.testing.assert_allclose((w @ w.T).numpy(), np.eye(2), atol=1e-5)  # orthogonal rows, gain 1
    assert float(small.actor[-1].weight.detach().abs().max()) < 0.01
    assert float(seed.actor[-1].bias.detach().abs().max()) == 0.0
    torch.manual_seed(0)
    ortho = CrowdAttentionGRUModule(**spaces, model_config={**base, "head_init": "orthogonal"})
    h = ortho.critic[0].weight.detach()
    np.testing.assert_allclose((h @ h.T).numpy(), 2.0 * np.eye(16), atol=1e-4)  # gain √2
    with pytest.raises(ValueError, match="actor_init"):
        CrowdAttentionGRUModule(**spaces, model_config={**base, "actor_init": "big"})
