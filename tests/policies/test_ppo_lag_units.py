"""PPO-Lagrangian pieces without Ray: cost GAE vs a hand computation, λ rules, learner state, loss terms."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from crowdgrid.policies.lagrange import LagrangeMultiplier, lagrange_settings

GAMMA, LAMBDA = 0.99, 0.95


# --- λ update rules (numpy only) ---


def test_lambda_sgd_rises_above_limit_and_falls_to_zero_below():
    lam = LagrangeMultiplier(
        lagrange_settings(
            {"cost_limit": 1.0, "lambda_init": 0.5, "lagrange_lr": 0.1, "lambda_optimizer": "sgd"}
        )
    )
    assert lam.update(3.0) == pytest.approx(0.5 + 0.1 * 2.0)
    assert lam.update(3.0) == pytest.approx(0.9)
    values = [lam.update(0.0) for _ in range(20)]
    assert values[0] == pytest.approx(0.8)
    assert all(b <= a for a, b in zip(values, values[1:]))
    assert min(values) == 0.0 and all(v >= 0.0 for v in values)


def test_lambda_adam_moves_about_lr_per_step_and_is_clamped():
    lam = LagrangeMultiplier(
        lagrange_settings(
            {
                "cost_limit": 0.4,
                "lambda_init": 0.1,
                "lagrange_lr": 0.01,
                "lambda_optimizer": "adam",
                "lambda_max": 0.125,
            }
        )
    )
    first = lam.update(100.0)
    assert first == pytest.approx(0.11, abs=1e-6)  # Adam's first step is lr·sign(gradient)
    for _ in range(10):
        lam.update(100.0)
    assert lam.value == 0.125  # λ_max
    low = LagrangeMultiplier(lagrange_settings({"cost_limit": 0.4, "lambda_init": 0.05, "lagrange_lr": 0.01}))
    values = [low.update(0.0) for _ in range(10)]
    assert values[0] == pytest.approx(0.04, abs=1e-6)
    assert values[-1] == 0.0 and min(values) >= 0.0


def test_lambda_pid_and_skipped_updates():
    lam = LagrangeMultiplier(lagrange_settings({"cost_limit": 1.0, "pid": {}}))
    assert lam.update(None) == pytest.approx(0.1) and lam.update(math.nan) == pytest.approx(0.1)
    assert lam.updates == 0
    # e = 2: I = 2, D = 2 → 0.05·2 + 0.0005·2 + 0.1·2
    assert lam.update(3.0) == pytest.approx(0.301)
    # e = -1: I = 1, D = 0 → max(0, -0.05 + 0.0005) = 0
    assert lam.update(0.0) == 0.0
    state = lam.get_state()
    other = LagrangeMultiplier(lagrange_settings({"cost_limit": 1.0, "pid": {}}))
    other.set_state(state)
    assert other.get_state() == state


def test_lagrange_settings_reject_bad_values():
    with pytest.raises(ValueError, match="lambda_optimizer"):
        lagrange_settings({"lambda_optimizer": "rmsprop"})
    with pytest.raises(ValueError, match="lagrange_lr"):
        lagrange_settings({"lagrange_lr": -1.0})
    with pytest.raises(ValueError, match="cost_limt"):
        lagrange_settings({"cost_limt": 1.0})


# --- cost GAE ---


def test_row_costs_alignment():
    from crowdgrid.policies.ppo_lag import row_costs

    # 3 real steps + phantom: 4 rows, 5 infos (reset info, 3 step infos, duplicated last info)
    infos = [{"cost": 9.0}, {"cost": 1.0}, {}, {"cost": 2.0}, {"cost": 2.0}]
    np.testing.assert_array_equal(row_costs(infos, 4), [1.0, 0.0, 2.0, 0.0])
    with pytest.raises(ValueError):
        row_costs(infos, 3)


def _hand_cost_targets(costs, terminated, v, gamma=GAMMA, lam=LAMBDA):
    """Reference: R_c for one chunk with constant V_c = v (bootstrap v unless terminated)."""
    n = len(costs)
    adv = np.zeros(n)
    nxt = 0.0
    for t in reversed(range(n)):
        last = t == n - 1
        v_next = 0.0 if (last and terminated) else v
        delta = costs[t] + gamma * v_next - v
        nxt = delta + (0.0 if last else gamma * lam * nxt)
        adv[t] = nxt
    return adv + v


@pytest.fixture(scope="module")
def runner_and_config():
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
    from tiny_grid import tiny_config

    cfg = tiny_config(cost_limit=1.0, lambda_init=0.5, lagrange_lr=0.1, lambda_optimizer="sgd")
    return SingleAgentEnvRunner(config=cfg), cfg


def test_cost_gae_equals_hand_computation(runner_and_config):
    import torch
    from ray.rllib.core import DEFAULT_MODULE_ID

    from crowdgrid.policies.ppo_lag import COST_ADVANTAGES, COST_VALUE_TARGETS

    runner, cfg = runner_and_config
    episodes = runner.sample(num_timesteps=60)
    kinds = {(bool(e.is_terminated), bool(e.is_truncated)) for e in episodes}
    assert (True, False) in kinds and (False, True) in kinds  # terminal and truncated chunks present
    learner = cfg.build_learner(spaces=runner.get_spaces())
    module = learner.module[DEFAULT_MODULE_ID]
    v = 0.5
    with torch.no_grad():
        for p in module.cost_vf.parameters():
            p.zero_()
        module.cost_vf.bias.fill_(v)
    expected = []
    for e in episodes:
        costs = [float(i.get("cost", 0.0)) for i in e.get_infos()[1:]]
        assert len(costs) == len(e)
        ref = _hand_cost_targets(costs, bool(e.is_terminated), v, gamma=cfg.gamma, lam=cfg.lambda_)
        expected.append(np.append(ref, 0.0))  # + the phantom bootstrap row (masked out of the loss)
    batch = learner._learner_connector(
        rl_module=learner.module,
        batch={},
        episodes=copy.deepcopy(episodes),
        shared_data={},
        metrics=learner.metrics,
    )
    targets = batch[DEFAULT_MODULE_ID][COST_VALUE_TARGETS].numpy()
    adv = batch[DEFAULT_MODULE_ID][COST_ADVANTAGES].numpy()
    mask = batch[DEFAULT_MODULE_ID]["loss_mask"].numpy()
    want = np.concatenate(expected)
    assert any(i.get("cost", 0.0) > 0 for e in episodes for i in e.get_infos()[1:])  # costs do occur
    assert targets.shape == want.shape == mask.shape
    np.testing.assert_allclose(targets[mask], want[mask], rtol=1e-5, atol=1e-5)
    raw = targets - v
    np.testing.assert_allclose(adv, raw - raw.mean(), rtol=1e-5, atol=1e-5)  # only centred
    assert abs(adv.mean()) < 1e-5


def test_learner_update_moves_lambda_before_sgd_and_logs_cvf(runner_and_config):
    from ray.rllib.core import ALL_MODULES, DEFAULT_MODULE_ID
    from ray.rllib.utils.metrics.metrics_logger import MetricsLogger

    runner, cfg = runner_and_config
    learner = cfg.build_learner(spaces=runner.get_spaces())
    episodes = runner.sample(num_timesteps=200)
    res = learner.update(
        episodes=episodes,
        timesteps={"num_env_steps_sampled_lifetime": 200, "episode_cost": 3.0},
        num_epochs=1,
        minibatch_size=100,
    )
    out = MetricsLogger.peek_results(res)
    assert learner.lagrange.value == pytest.approx(0.5 + 0.1 * 2.0)
    assert out[DEFAULT_MODULE_ID]["lagrange_multiplier"] == pytest.approx(0.7)  # used in this update
    assert out[ALL_MODULES]["lagrange_multiplier"] == pytest.approx(0.7)
    assert np.isfinite(out[DEFAULT_MODULE_ID]["cvf_loss"]) and out[DEFAULT_MODULE_ID]["cvf_loss"] >= 0
    # λ lives in the learner state
    state = learner.get_state()
    assert state["lagrange"]["lambda"] == pytest.approx(0.7)
    fresh = cfg.build_learner(spaces=runner.get_spaces())
    assert fresh.lagrange.value == pytest.approx(0.5)
    fresh.set_state(state)
    assert fresh.lagrange.value == pytest.approx(0.7)
    # below the limit λ falls, never below 0
    for _ in range(10):
        learner.update(
            episodes=runner.sample(num_timesteps=100),
            timesteps={"num_env_steps_sampled_lifetime": 300, "episode_cost": 0.0},
            num_epochs=1,
            minibatch_size=100,
        )
    assert learner.lagrange.value == 0.0


@pytest.mark.parametrize("as_terminal", [False, True])
def test_truncations_as_terminal_stop_the_reward_and_cost_bootstrap(runner_and_config, as_terminal):
    # Preset.truncation_as_terminal puts TruncationsAsTerminal first in the learner pipeline: env time-outs
    # get no bootstrap in the reward GAE or the cost GAE; fragment cuts (not done) still bootstrap.
    import torch
    from ray.rllib.core import DEFAULT_MODULE_ID
    from ray.rllib.evaluation.postprocessing import Postprocessing

    from crowdgrid.policies.ppo_lag import COST_VALUE_TARGETS

    runner, cfg = runner_and_config
    if as_terminal:
        cfg = cfg.copy(copy_frozen=False)
        cfg.learners(learner_config_dict={**cfg.learner_config_dict, "truncation_as_terminal": True})
    episodes = runner.sample(num_timesteps=60)
    env_truncated = [bool(e.is_truncated) and e.is_done for e in episodes]
    assert any(env_truncated) and not all(e.is_done for e in episodes)  # time-outs and cut chunks present
    learner = cfg.build_learner(spaces=runner.get_spaces())
    module = learner.module[DEFAULT_MODULE_ID]
    v = 0.5
    with torch.no_grad():
        for head in (module.vf, module.cost_vf):
            for p in head.parameters():
                p.zero_()
            head.bias.fill_(v)
    want_r, want_c = [], []
    for e, timed_out in zip(episodes, env_truncated):
        terminal = bool(e.is_terminated) or (as_terminal and timed_out)
        rewards = [float(r) for r in e.get_rewards()]
        costs = [float(i.get("cost", 0.0)) for i in e.get_infos()[1:]]
        want_r.append(
            np.append(_hand_cost_targets(rewards, terminal, v, gamma=cfg.gamma, lam=cfg.lambda_), 0)
        )
        want_c.append(np.append(_hand_cost_targets(costs, terminal, v, gamma=cfg.gamma, lam=cfg.lambda_), 0))
    batch = learner._learner_connector(
        rl_module=learner.module, batch={}, episodes=copy.deepcopy(episodes), shared_data={},
        metrics=learner.metrics,
    )  # fmt: skip
    b = batch[DEFAULT_MODULE_ID]
    mask = b["loss_mask"].numpy()
    np.testing.assert_allclose(
        b[Postprocessing.VALUE_TARGETS].numpy()[mask], np.concatenate(want_r)[mask], rtol=1e-5, atol=1e-5
    )
    np.testing.assert_allclose(
        b[COST_VALUE_TARGETS].numpy()[mask], np.concatenate(want_c)[mask], rtol=1e-5, atol=1e-5
    )


def test_plain_ppo_learner_installs_truncations_as_terminal_before_add_one_ts():
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
    from tiny_grid import tiny_config

    from crowdgrid.policies.fast_learner import FastPPOTorchLearner
    from crowdgrid.policies.lagrange import lagrange_settings

    names = {}
    for flag in (False, True):
        cfg = tiny_config(algo="ppo").learners(
            learner_class=FastPPOTorchLearner,
            learner_config_dict=lagrange_settings({"truncation_as_terminal": flag}),
        )
        learner = cfg.build_learner(spaces=SingleAgentEnvRunner(config=cfg).get_spaces())
        names[flag] = [type(c).__name__ for c in learner._learner_connector.connectors]
    assert "TruncationsAsTerminal" not in names[False]
    order = names[True]
    assert order.index("TruncationsAsTerminal") < order.index("AddOneTsToEpisodesAndTruncate")
