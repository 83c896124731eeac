"""PPO-Lagrangian on RLlib's new API stack (RLModule / Learner / ConnectorV2), generic over modules and envs.

References: Ray, Achiam & Amodei, "Benchmarking Safe Exploration in Deep RL" (2019), PPO-Lagrangian;
OmniSafe ``common/lagrange.py`` / ``ppo_lag.py`` and SafePO (algorithm references only); Stooke, Achiam &
Abbeel, "Responsive Safety in RL by PID Lagrangian Methods" (ICML 2020) for the PID option (FSRL form).

Four parts:

1. **Module.** Any RLModule with ``ValueFunctionAPI`` and ``compute_cost_values(batch, embeddings=None)``
   (e.g. :class:`crowdgrid.policies.modules.MaskedGridModule`). If it also has ``cost_critic_parameters()``,
   the cost critic gets its own Adam (seed: half the policy learning rate, or of each point of an lr
   schedule).
2. :class:`CostGAE`, a learner connector inserted after ``GeneralAdvantageEstimation``: per-step costs from
   ``infos["cost"]`` (the cost of action *t* is in ``infos[t + 1]``; the phantom bootstrap row of
   ``AddOneTsToEpisodesAndTruncate`` gets 0), cost values under ``no_grad``, then
   δᶜ_t = c_t + γ(1 − term_t)V_c(s_{t+1}) − V_c(s_t), Aᶜ_t = δᶜ_t + γλ(1 − done_t)Aᶜ_{t+1}, R_c = Aᶜ + V_c.
   Truncations bootstrap unless the learner setting ``truncation_as_terminal`` (the seed's choice) makes
   them terminal for both GAEs (:class:`~crowdgrid.policies.cost_connectors.TruncationsAsTerminal`). Cost
   advantages are only centred (OmniSafe); ``standardize_cost_adv=True`` standardises them (seed). Columns
   ``cost_advantages`` and ``cost_value_targets``.
3. :class:`PPOLagLearner`: advantages Â = (Ã_r − λ·Ã_c)/(1 + λ) with λ detached, PPO's clipped loss, plus
   ``cvf_coeff · masked_mean((V_c − R_c)²)``; logs ``cvf_loss`` and ``lagrange_multiplier``.
4. **λ** lives in the learner state (``get_state()["lagrange"]``, so it survives checkpoints) and is updated
   in ``before_gradient_based_update`` — once per iteration, after sampling, before the first SGD epoch
   (OmniSafe's order) — from J_c, the mean undiscounted episode cost over the last ``cost_window`` finished
   episodes, across iterations as in the seed (:class:`PPOLag`'s ``training_step`` sums each episode's
   chunks and passes the totals of the episodes that ended; the learner keeps the window with λ):

   * ``lambda_optimizer="sgd"``: λ ← λ + η_λ (J_c − d);
   * ``"adam"`` (seed, OmniSafe): one Adam step on L_λ = −λ (J_c − d), so λ moves ≈ η_λ per iteration;
   * ``pid={"kp", "ki", "kd"}``: e = J_c − d, I ← max(0, I + e), D = max(0, e − e_prev),
     λ = K_p e + K_i I + K_d D;

   then λ ← clip(λ, 0, λ_max) (the seed lacks the clamp at 0; we keep it). No update until an episode has
   completed (J_c is NaN before).

Configure with ``PPOConfig(algo_class=PPOLag)`` (or :func:`ppo_lag_config`) and
``.learners(learner_class=PPOLagLearner, learner_config_dict={...})``; keys and defaults in
:data:`LAGRANGE_DEFAULTS` (the seed's crowd-env setting: d = 0.4, λ₀ = 0.1, Adam 1.6e-3, N_win = 32).
"""

from __future__ import annotations

from typing import Any

from ray.rllib.algorithms.ppo import PPO, PPOConfig
from ray.rllib.core import ALL_MODULES
from ray.rllib.execution.rollout_ops import synchronous_parallel_sample
from ray.rllib.utils.metrics import (
    ENV_RUNNER_RESULTS,
    ENV_RUNNER_SAMPLING_TIMER,
    LEARNER_RESULTS,
    LEARNER_UPDATE_TIMER,
    NUM_ENV_STEPS_SAMPLED_LIFETIME,
    NUM_MODULE_STEPS_TRAINED_LIFETIME,
    SYNCH_WORKER_WEIGHTS_TIMER,
    TIMERS,
)

# The connectors, learner and callback live in their own modules; they are re-exported here because
# checkpoints pickle class paths under ``crowdgrid.policies.ppo_lag`` and user code imports them from here.
from crowdgrid.policies.cost_callback import EpisodeCostCallback, episode_cost, episode_metrics
from crowdgrid.policies.cost_connectors import (
    COST_ADVANTAGES,
    COST_VALUE_TARGETS,
    CostGAE,
    TruncationsAsTerminal,
    install_truncations_as_terminal,
    row_costs,
)
from crowdgrid.policies.lagrange import (
    LAGRANGE_DEFAULTS,
    EpisodeCostSums,
    LagrangeMultiplier,
    lagrange_settings,
)
from crowdgrid.policies.ppo_lag_learner import EPISODE_COST, FINISHED_EPISODE_COSTS, PPOLagLearner, half_lr

__all__ = [
    "COST_ADVANTAGES",
    "COST_VALUE_TARGETS",
    "EPISODE_COST",
    "FINISHED_EPISODE_COSTS",
    "LAGRANGE_DEFAULTS",
    "CostGAE",
    "EpisodeCostCallback",
    "LagrangeMultiplier",
    "PPOLag",
    "PPOLagLearner",
    "TruncationsAsTerminal",
    "episode_cost",
    "episode_metrics",
    "half_lr",
    "install_truncations_as_terminal",
    "ppo_lag_config",
    "row_costs",
]


class PPOLag(PPO):
    """PPO whose ``training_step`` passes the costs of the episodes that ended in the batch to the learners,
    which keep J_c over the last ``cost_window`` of them and update λ first."""

    def _finished_episode_costs(self, episodes: list[Any]) -> list[float]:
        """Sum each sampled chunk's cost into its episode; the totals of the episodes that ended."""
        if not hasattr(self, "_running_costs"):  # per driver; a restored run starts its episodes afresh
            self._running_costs = EpisodeCostSums()
        key = (self.config.learner_config_dict or {}).get("cost_key", "cost")
        finished = []
        for chunk in episodes:
            total = self._running_costs.add(chunk.id_, episode_cost([chunk], key), bool(chunk.is_done))
            if total is not None:
                finished.append(total)
        return finished

    def training_step(self) -> None:
        if not self.config.enable_env_runner_and_connector_v2:
            raise ValueError("PPOLag runs on RLlib's new API stack only")
        with self.metrics.log_time((TIMERS, ENV_RUNNER_SAMPLING_TIMER)):
            by_agent = self.config.count_steps_by == "agent_steps"
            episodes, env_runner_results = synchronous_parallel_sample(
                worker_set=self.env_runner_group,
                max_agent_steps=self.config.total_train_batch_size if by_agent else None,
                max_env_steps=None if by_agent else self.config.total_train_batch_size,
                sample_timeout_s=self.config.sample_timeout_s,
                _uses_new_env_runners=True,
                _return_metrics=True,
            )
            if not episodes:
                return
            self.metrics.aggregate(env_runner_results, key=ENV_RUNNER_RESULTS)
        finished = self._finished_episode_costs(episodes)
        with self.metrics.log_time((TIMERS, LEARNER_UPDATE_TIMER)):
            learner_results = self.learner_group.update(
                episodes=episodes,
                timesteps={
                    NUM_ENV_STEPS_SAMPLED_LIFETIME: self.metrics.peek(
                        (ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME)
                    ),
                    NUM_MODULE_STEPS_TRAINED_LIFETIME: self.metrics.peek(
                        (LEARNER_RESULTS, ALL_MODULES, NUM_MODULE_STEPS_TRAINED_LIFETIME), default=0
                    ),
                    FINISHED_EPISODE_COSTS: finished,
                },
                num_epochs=self.config.num_epochs,
                minibatch_size=self.config.minibatch_size,
                shuffle_batch_per_epoch=self.config.shuffle_batch_per_epoch,
            )
            self.metrics.aggregate(learner_results, key=LEARNER_RESULTS)
        with self.metrics.log_time((TIMERS, SYNCH_WORKER_WEIGHTS_TIMER)):
            modules_to_update = set(learner_results[0].keys()) - {ALL_MODULES}
            self.env_runner_group.sync_weights(
                from_worker_or_learner_group=self.learner_group,
                policies=modules_to_update,
                inference_only=True,
            )


def ppo_lag_config(**lagrange: Any) -> PPOConfig:
    """A ``PPOConfig`` for :class:`PPOLag` with :class:`PPOLagLearner` and :class:`EpisodeCostCallback`."""
    settings = lagrange_settings(lagrange)
    return (
        PPOConfig(algo_class=PPOLag)
        .learners(learner_class=PPOLagLearner, learner_config_dict=settings)
        .callbacks(EpisodeCostCallback)
    )
