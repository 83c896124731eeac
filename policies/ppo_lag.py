"""PPO-Lagrangian on RLlib's new API stack (RLModule / Learner / ConnectorV2), generic over modules and envs.

References: Ray, Achiam & Amodei, "Benchmarking Safe Exploration in Deep RL" (2019), PPO-Lagrangian;
OmniSafe ``common/lagrange.py`` / ``ppo_lag.py`` and SafePO (algorithm references only); Stooke, Achiam &
Abbeel, "Responsive Safety in RL by PID Lagrangian Methods" (ICML 2020) for the PID option (FSRL form).
Normative: ``shared/spec/uncertainty_and_safety.md`` §4.2 and ``shared/spec/rllib.md`` §5.

Four parts:

1. **Module.** Any RLModule with ``ValueFunctionAPI`` and ``compute_cost_values(batch, embeddings=None)``
   (e.g. :class:`crowdgrid.policies.modules.MaskedGridModule`). If it also has ``cost_critic_parameters()``,
   the cost critic gets its own Adam (seed: half the policy learning rate, or of each point of an lr
   schedule).
2. :class:`CostGAE`, a learner connector inserted after ``GeneralAdvantageEstimation``: per-step costs from
   ``infos["cost"]`` (the cost of action *t* is in ``infos[t + 1]``; the phantom bootstrap row of
   ``AddOneTsToEpisodesAndTruncate`` gets 0), cost values under ``no_grad``, then
   δᶜ_t = c_t + γ(1 − term_t)V_c(s_{t+1}) − V_c(s_t), Aᶜ_t = δᶜ_t + γλ(1 − done_t)Aᶜ_{t+1}, R_c = Aᶜ + V_c.
   Truncations bootstrap (``cost_truncation_as_terminal=True`` treats env truncations as terminal, as the
   seed does). Cost advantages are only centred (OmniSafe); ``standardize_cost_adv=True`` standardises them
   (seed). Columns ``cost_advantages`` and ``cost_value_targets``.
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

import numpy as np
import torch
from ray.rllib.algorithms.ppo import PPO, PPOConfig
from ray.rllib.algorithms.ppo.torch.ppo_torch_learner import PPOTorchLearner
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.connectors.common.numpy_to_tensor import NumpyToTensor
from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.connectors.learner import AddOneTsToEpisodesAndTruncate, GeneralAdvantageEstimation
from ray.rllib.core import ALL_MODULES
from ray.rllib.core.columns import Columns
from ray.rllib.env.multi_agent_episode import MultiAgentEpisode
from ray.rllib.evaluation.postprocessing import Postprocessing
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
from ray.rllib.utils.numpy import convert_to_numpy
from ray.rllib.utils.postprocessing.value_predictions import compute_value_targets
from ray.rllib.utils.postprocessing.zero_padding import split_and_zero_pad_n_episodes, unpad_data_if_necessary

from crowdgrid.policies.fast_learner import FusedGradientsMixin, adam
from crowdgrid.policies.ppo_loss import SeedValueClipMixin, install_old_values
from crowdgrid.policies.lagrange import (
    LAGRANGE_DEFAULTS,
    EpisodeCostWindow,
    LagrangeMultiplier,
    lagrange_settings,
)

__all__ = [
    "COST_ADVANTAGES",
    "COST_VALUE_TARGETS",
    "LAGRANGE_DEFAULTS",
    "CostGAE",
    "EpisodeCostCallback",
    "LagrangeMultiplier",
    "PPOLag",
    "PPOLagLearner",
    "episode_cost",
    "episode_metrics",
    "half_lr",
    "ppo_lag_config",
    "row_costs",
]

COST_ADVANTAGES = "cost_advantages"
COST_VALUE_TARGETS = "cost_value_targets"
EPISODE_COST = "episode_cost"
FINISHED_EPISODE_COSTS = "finished_episode_costs"
"""``timesteps`` key of a learner update: the costs of the episodes that ended in this batch (oldest first)."""
_TRUNC_KEY = "_crowdgrid_env_truncated"


def half_lr(lr: float | list[list[float]]) -> float | list[list[float]]:
    """The cost critic's default learning rate: half the policy's (seed), point by point for a schedule."""
    if isinstance(lr, (list, tuple)):
        return [[int(step), 0.5 * float(value)] for step, value in lr]
    return 0.5 * float(lr)


def row_costs(infos: list[dict[str, Any]], length: int, cost_key: str = "cost") -> np.ndarray:
    """Per-row costs of an episode chunk of ``length`` rows after ``AddOneTsToEpisodesAndTruncate``.

    ``infos`` has ``length + 1`` entries (entry 0 is the reset/previous-chunk info); the cost of action *t*
    is in ``infos[t + 1]``, and the last (phantom bootstrap) row gets 0.
    """
    if len(infos) != length + 1:
        raise ValueError(f"expected {length + 1} infos for a chunk of {length} rows, got {len(infos)}")
    costs = [float((i or {}).get(cost_key, 0.0)) for i in infos[1:length]] + [0.0]
    return np.asarray(costs, dtype=np.float32)


class _RecordEnvTruncations(ConnectorV2):
    """Records which chunks the *env* truncated (``AddOneTsToEpisodesAndTruncate`` marks every cut chunk)."""

    def __call__(self, *, rl_module, batch, episodes, shared_data=None, **kwargs):
        if shared_data is not None:
            shared_data[_TRUNC_KEY] = {
                id(e): bool(e.is_truncated)
                for e in self.single_agent_episode_iterator(episodes, agents_that_stepped_only=False)
            }
        return batch


class TruncationsAsTerminal(ConnectorV2):
    """Learner connector (put it first): env-truncated episodes become terminated ones, so neither the reward
    GAE nor :class:`CostGAE` bootstraps at a time-out — the seed's (CrowdNav++/GenSafeNav) treatment, where a
    robot that runs out the clock loses the value it was still expecting. Chunks cut at a fragment boundary
    are not done and stay bootstrapped. Installed by :func:`install_truncations_as_terminal` (learner setting
    ``truncation_as_terminal``, from ``Preset.truncation_as_terminal``)."""

    def __call__(self, *, rl_module, batch, episodes, shared_data=None, **kwargs):
        for e in self.single_agent_episode_iterator(episodes, agents_that_stepped_only=False):
            if e.is_truncated and not e.is_terminated:
                e.is_terminated = True
                e.is_truncated = False
        return batch


def install_truncations_as_terminal(learner: Any) -> None:
    """Put :class:`TruncationsAsTerminal` before ``AddOneTsToEpisodesAndTruncate`` in ``learner``'s pipeline
    when its ``learner_config_dict["truncation_as_terminal"]`` is set (after that connector every cut chunk
    looks truncated)."""
    if not (learner.config.learner_config_dict or {}).get("truncation_as_terminal"):
        return
    if learner._learner_connector is None or not learner.config.add_default_connectors_to_learner_pipeline:
        raise ValueError("truncation_as_terminal needs RLlib's default learner connectors")
    learner._learner_connector.insert_before(AddOneTsToEpisodesAndTruncate, TruncationsAsTerminal())


class CostGAE(ConnectorV2):
    """Learner connector: cost GAE from ``infos[cost_key]``, after ``GeneralAdvantageEstimation``."""

    def __init__(
        self,
        input_observation_space=None,
        input_action_space=None,
        *,
        gamma: float,
        lambda_: float,
        cost_key: str = "cost",
        standardize: bool = False,
        truncation_as_terminal: bool = False,
    ) -> None:
        super().__init__(input_observation_space, input_action_space)
        self.gamma = float(gamma)
        self.lambda_ = float(lambda_)
        self.cost_key = cost_key
        self.standardize = bool(standardize)
        self.truncation_as_terminal = bool(truncation_as_terminal)
        self._to_tensor: NumpyToTensor | None = None

    def __call__(self, *, rl_module, episodes, batch, shared_data=None, **kwargs):
        sa_episodes = list(self.single_agent_episode_iterator(episodes, agents_that_stepped_only=False))
        env_truncated = (shared_data or {}).get(_TRUNC_KEY, {})
        results: dict[str, dict[str, np.ndarray]] = {}
        device = None
        for module_id in list(batch.keys()):
            module = rl_module[module_id]
            inner = module.unwrapped() if hasattr(module, "unwrapped") else module
            if not hasattr(inner, "compute_cost_values"):
                continue
            mod_batch = batch[module_id]
            with torch.no_grad():
                cost_values = inner.compute_cost_values(mod_batch)
            device = cost_values.device
            cost_values = convert_to_numpy(cost_values)
            eps = [e for e in sa_episodes if e.module_id in (None, module_id)]
            lens = [len(e) for e in eps]
            cost_values = unpad_data_if_necessary(lens, cost_values)
            if cost_values.shape[0] != sum(lens):
                raise RuntimeError(
                    f"CostGAE: {cost_values.shape[0]} cost values for episodes of total length {sum(lens)}"
                )
            costs = np.concatenate([row_costs(e.get_infos(), len(e), self.cost_key) for e in eps])
            terminateds = unpad_data_if_necessary(lens, convert_to_numpy(mod_batch[Columns.TERMINATEDS]))
            truncateds = unpad_data_if_necessary(lens, convert_to_numpy(mod_batch[Columns.TRUNCATEDS]))
            terminateds = np.asarray(terminateds, dtype=np.float32)
            truncateds = np.asarray(truncateds, dtype=np.float32)
            if self.truncation_as_terminal:
                ends = np.cumsum(lens) - 2  # the last real row of every chunk
                for e, end in zip(eps, ends):
                    if env_truncated.get(id(e), False):
                        terminateds[end] = 1.0
                        truncateds[end] = 0.0
            targets = compute_value_targets(
                values=cost_values,
                rewards=costs,
                terminateds=terminateds,
                truncateds=truncateds,
                gamma=self.gamma,
                lambda_=self.lambda_,
            )
            advantages = targets - cost_values
            advantages = advantages - advantages.mean()
            if self.standardize:
                advantages = advantages / max(1e-4, float(advantages.std()))
            if inner.is_stateful():
                seq = inner.model_config["max_seq_len"]
                advantages = np.stack(split_and_zero_pad_n_episodes(advantages, lens, seq), axis=0)
                targets = np.stack(split_and_zero_pad_n_episodes(targets, lens, seq), axis=0)
            results[module_id] = {
                COST_ADVANTAGES: advantages.astype(np.float32),
                COST_VALUE_TARGETS: np.asarray(targets, dtype=np.float32),
            }
        if results:
            if self._to_tensor is None:
                self._to_tensor = NumpyToTensor(as_learner_connector=True, device=device)
            tensors = self._to_tensor(rl_module=rl_module, batch=results, episodes=episodes)
            for module_id, cols in tensors.items():
                batch[module_id].update(cols)
        return batch


class PPOLagLearner(FusedGradientsMixin, SeedValueClipMixin, PPOTorchLearner):
    """PPO torch learner with a cost critic, cost GAE and the Lagrange multiplier (see module docstring)."""

    def build(self) -> None:
        self.lagrange_settings = lagrange_settings(self.config.learner_config_dict)
        self.lagrange = LagrangeMultiplier(self.lagrange_settings)
        self.cost_window = EpisodeCostWindow(self.lagrange_settings["cost_window"])
        super().build()
        if self._learner_connector is not None and self.config.add_default_connectors_to_learner_pipeline:
            self._learner_connector.insert_after(
                GeneralAdvantageEstimation,
                CostGAE(
                    gamma=self.config.gamma,
                    lambda_=self.config.lambda_,
                    cost_key=self.lagrange_settings["cost_key"],
                    standardize=self.lagrange_settings["standardize_cost_adv"],
                    truncation_as_terminal=self.lagrange_settings["cost_truncation_as_terminal"],
                ),
            )
            if self.lagrange_settings["cost_truncation_as_terminal"]:
                self._learner_connector.insert_before(AddOneTsToEpisodesAndTruncate, _RecordEnvTruncations())
        install_truncations_as_terminal(self)
        install_old_values(self)

    def configure_optimizers_for_module(self, module_id, config=None) -> None:
        module = self._module[module_id]
        inner = module.unwrapped() if hasattr(module, "unwrapped") else module
        if not hasattr(inner, "cost_critic_parameters") or not any(True for _ in inner.parameters()):
            return super().configure_optimizers_for_module(module_id, config)
        cost_ids = {id(p) for p in inner.cost_critic_parameters()}
        params = self.get_parameters(module)
        main = [p for p in params if id(p) not in cost_ids]
        cost = [p for p in params if id(p) in cost_ids]
        eps = self.lagrange_settings["adam_eps"]
        self.register_optimizer(
            module_id=module_id, optimizer=adam(main, eps), params=main, lr_or_lr_schedule=config.lr
        )
        cost_lr = self.lagrange_settings["cost_lr"]
        self.register_optimizer(
            module_id=module_id,
            optimizer_name="cost_critic",
            optimizer=adam(cost, eps),
            params=cost,
            lr_or_lr_schedule=half_lr(config.lr) if cost_lr is None else float(cost_lr),
        )

    def before_gradient_based_update(self, *, timesteps: dict[str, Any]) -> None:
        super().before_gradient_based_update(timesteps=timesteps)
        if FINISHED_EPISODE_COSTS in timesteps:  # PPOLag: J_c over the last cost_window episodes
            self.cost_window.extend(timesteps[FINISHED_EPISODE_COSTS])
            jc = self.cost_window.mean()
        else:  # a caller that computes J_c itself
            jc = timesteps.get(EPISODE_COST)
        lam = self.lagrange.update(jc)
        self.metrics.log_value((ALL_MODULES, "lagrange_multiplier"), lam, window=1)
        if jc is not None:
            self.metrics.log_value((ALL_MODULES, "cost_window_mean"), float(jc), window=1)

    def update_lagrange(self, mean_episode_cost: float | None) -> float:
        """Update λ from J_c outside ``update()`` (the 'simpler alternative' of spec §5); returns λ."""
        return self.lagrange.update(mean_episode_cost)

    def compute_loss_for_module(self, *, module_id, config, batch, fwd_out):
        if COST_ADVANTAGES not in batch:
            return super().compute_loss_for_module(
                module_id=module_id, config=config, batch=batch, fwd_out=fwd_out
            )
        lam = float(self.lagrange.value)
        batch = dict(batch)
        batch[Postprocessing.ADVANTAGES] = (
            batch[Postprocessing.ADVANTAGES] - lam * batch[COST_ADVANTAGES]
        ) / (1.0 + lam)
        total = super().compute_loss_for_module(
            module_id=module_id, config=config, batch=batch, fwd_out=fwd_out
        )
        module = self.module[module_id].unwrapped()
        cost_values = module.compute_cost_values(batch, embeddings=fwd_out.get(Columns.EMBEDDINGS))
        sq = torch.pow(cost_values - batch[COST_VALUE_TARGETS], 2.0)
        if Columns.LOSS_MASK in batch:
            mask = batch[Columns.LOSS_MASK]
            cvf_loss = torch.sum(sq[mask]) / torch.clamp(torch.sum(mask), min=1)
        else:
            cvf_loss = torch.mean(sq)
        total = total + float(self.lagrange_settings["cvf_coeff"]) * cvf_loss
        self.metrics.log_value((module_id, "cvf_loss"), cvf_loss, window=1)
        self.metrics.log_value((module_id, "lagrange_multiplier"), lam, window=1)
        return total

    def get_state(self, components=None, *, not_components=None, **kwargs):
        state = super().get_state(components, not_components=not_components, **kwargs)
        state["lagrange"] = self.lagrange.get_state()
        state["cost_window"] = self.cost_window.get_state()
        return state

    def set_state(self, state) -> None:
        super().set_state(state)
        if "lagrange" in state:
            self.lagrange.set_state(state["lagrange"])
        if "cost_window" in state:
            self.cost_window.set_state(state["cost_window"])


def _robot_episodes(episode: Any) -> list[Any]:
    if isinstance(episode, MultiAgentEpisode):
        eps = episode.agent_episodes
        robots = [e for aid, e in eps.items() if str(aid).startswith("robot")]
        return robots or list(eps.values())
    return [episode]


def episode_cost(chunks: list[Any], cost_key: str = "cost") -> float:
    """Undiscounted cost of an episode given all its chunks (each chunk's ``get_infos()[1:]``)."""
    total = 0.0
    for chunk in chunks:
        for e in _robot_episodes(chunk):
            total += sum(float((i or {}).get(cost_key, 0.0)) for i in e.get_infos()[1:])
    return total


def episode_metrics(final_info: dict[str, Any] | None) -> dict[str, float]:
    """Per-episode metrics from an episode's final info, for both env families (and both their shells).

    The record is ``final_info["episode"]`` (gymnasium / PettingZoo shells) or ``final_info`` itself
    (VectorEnv infos after ``DictInfoToList``). Keys read:

    * ``success`` (grid and crowd);
    * ``collisions``: the grid world's count of collisions in the episode; for the crowd env, whose record
      has the boolean outcome ``collision`` instead (a collision ends the episode), 0 or 1. The grid's
      *per-step* ``collision`` flag is never used: its records always carry ``collisions``;
    * ``masked_moves`` and ``illegal`` (grid only; ``illegal`` = collisions + masked moves if absent).

    Keys an env does not provide are left out (e.g. no ``illegal`` for the continuous crowd env).
    """
    info = final_info or {}
    record = info.get("episode") if isinstance(info.get("episode"), dict) else info
    values: dict[str, float] = {}
    if "success" in record:
        values["success"] = float(record["success"])
    if "collisions" in record:
        values["collisions"] = float(record["collisions"])
    elif "collision" in record and ("outcome" in record or "event" in record or "timeout" in record):
        values["collisions"] = float(bool(record["collision"]))  # crowd episode outcome
    if "masked_moves" in record:
        values["masked_moves"] = float(record["masked_moves"])
    if "illegal" in record:
        values["illegal"] = float(record["illegal"])
    elif "collisions" in record and "masked_moves" in record:
        values["illegal"] = float(record["collisions"]) + float(record["masked_moves"])
    return values


class EpisodeCostCallback(RLlibCallback):
    """Logs per finished episode: ``episode_cost`` and, from the final info (see :func:`episode_metrics`),
    ``episode_success``, ``episode_collisions`` and, on the grid world, ``episode_masked_moves`` and
    ``episode_illegal``, each as a mean metric with window ``cost_window``.

    These are for the training log only. RLlib's mean metrics restart at every reduce, so each iteration's
    value is the mean over the episodes that ended in that iteration (at most ``cost_window`` of them). λ does
    not read them: :class:`PPOLag` sums the sampled chunks itself and the learner keeps J_c over the last
    ``cost_window`` finished episodes (:class:`~crowdgrid.policies.lagrange.EpisodeCostWindow`)."""

    def on_episode_end(
        self, *, episode, prev_episode_chunks=None, env_runner=None, metrics_logger=None, **kw
    ):
        if metrics_logger is None:
            return
        settings = {**LAGRANGE_DEFAULTS}
        if env_runner is not None:
            settings.update(dict(env_runner.config.learner_config_dict or {}))
        window = int(settings["cost_window"])
        chunks = [*(prev_episode_chunks or []), episode]
        metrics_logger.log_value(
            EPISODE_COST, episode_cost(chunks, settings["cost_key"]), reduce="mean", window=window
        )
        last = _robot_episodes(episode)[0].get_infos(-1) or {}
        for k, v in episode_metrics(last).items():
            metrics_logger.log_value(f"episode_{k}", v, reduce="mean", window=window)


class PPOLag(PPO):
    """PPO whose ``training_step`` passes the costs of the episodes that ended in the batch to the learners,
    which keep J_c over the last ``cost_window`` of them and update λ first."""

    def _finished_episode_costs(self, episodes: list[Any]) -> list[float]:
        """Sum each sampled chunk's cost into its episode; the totals of the episodes that ended."""
        if not hasattr(self, "_running_costs"):
            self._running_costs = EpisodeCostWindow(1)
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
