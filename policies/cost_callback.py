"""Training-log metrics of finished episodes: the episode cost and the outcome counts, for both env families.

:class:`EpisodeCostCallback` logs, per finished episode, ``episode_cost`` (the undiscounted sum of
``infos["cost"]``, :func:`episode_cost`) and the record of :func:`episode_metrics`.
"""

from __future__ import annotations

from typing import Any

from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.env.multi_agent_episode import MultiAgentEpisode

from crowdgrid.policies.lagrange import LAGRANGE_DEFAULTS
from crowdgrid.policies.ppo_lag_learner import EPISODE_COST

__all__ = ["EpisodeCostCallback", "episode_cost", "episode_metrics"]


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
    """Per-episode metrics from an episode's final info: its ``"episode"`` record, which every shell of both
    env families writes (:mod:`crowdgrid.envs.infos`, the grid core's ``episode_records``).

    ``success``; ``collisions`` (the grid record's count, or the crowd record's boolean ``collision``, as a
    collision ends a crowd episode); and, from the grid record, ``masked_moves`` and ``illegal``. Keys an
    env's record lacks are left out; an info without a record gives ``{}``.
    """
    record = (final_info or {}).get("episode")
    if not isinstance(record, dict):
        return {}
    values: dict[str, float] = {}
    if "success" in record:
        values["success"] = float(record["success"])
    if "collisions" in record:
        values["collisions"] = float(record["collisions"])
    elif "collision" in record:
        values["collisions"] = float(bool(record["collision"]))
    for key in ("masked_moves", "illegal"):
        if key in record:
            values[key] = float(record[key])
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
