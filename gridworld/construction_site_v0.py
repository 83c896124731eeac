"""PettingZoo entry points of the construction-site grid world (``crowdgrid/ConstructionSite-v0``).

``parallel_env(**config)`` returns the :class:`~crowdgrid.gridworld.env.ConstructionSiteParallelEnv`;
``env(**config)`` the AEC view (order-enforced ``parallel_to_aec``), ``raw_env`` the same. Keywords are
the fields of :class:`~crowdgrid.gridworld.config.GridConfig`; ``max_cycles`` is an alias of
``max_steps``. The full description (spaces, channels, rewards, cost) is the docstring of
:mod:`crowdgrid.gridworld.env`.
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec

from crowdgrid.gridworld.env import ConstructionSiteParallelEnv

__all__ = ["ConstructionSiteParallelEnv", "env", "parallel_env", "raw_env"]


def parallel_env(**config: Any) -> ConstructionSiteParallelEnv:
    """The ParallelEnv (agents ``robot_0`` [, ``human_0``, ``obstacle_0``])."""
    return ConstructionSiteParallelEnv(**config)


def raw_env(**config: Any):
    """AEC env: ``parallel_to_aec(parallel_env(**config))``."""
    return parallel_to_aec(parallel_env(**config))


def env(**config: Any):
    """AEC env (order enforcing, as PettingZoo's ``env()`` convention)."""
    return raw_env(**config)
