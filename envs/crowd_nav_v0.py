"""PettingZoo factories of the crowd-navigation env (``crowdgrid/CrowdNav-v0`` and its presets).

``parallel_env(**config)`` returns :class:`crowdgrid.envs.env.CrowdNavParallelEnv`; ``env(**config)`` its AEC
form (``parallel_to_aec``, order-enforced); ``raw_env(**config)`` the AEC form without the order-enforcing
wrapper. Keywords: ``scenario=`` (``"default"``, ``"rushing"``, ``"social_force"``, ``"groups"``,
``"square"``, ``"dense"``), any :class:`crowdgrid.envs.config.CrowdConfig` field, ``max_cycles=``
(alias of ``max_steps``), ``render_mode=`` and ``config=`` (a ready ``CrowdConfig``).
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec, parallel_to_aec_wrapper

from crowdgrid.envs.env import CrowdNavParallelEnv

__all__ = ["env", "parallel_env", "raw_env"]


def parallel_env(**config: Any) -> CrowdNavParallelEnv:
    """The ParallelEnv (the registry's ``parallel`` entry point)."""
    return CrowdNavParallelEnv(**config)


def raw_env(**config: Any) -> parallel_to_aec_wrapper:
    """The AEC env without PettingZoo's order-enforcing wrapper."""
    return parallel_to_aec_wrapper(CrowdNavParallelEnv(**config))


def env(**config: Any):
    """The AEC env (the registry's ``aec`` entry point)."""
    return parallel_to_aec(CrowdNavParallelEnv(**config))
