"""Register every crowdgrid env ID with RLlib (``ray.tune.register_env``), generated from the one registry.

``register_rllib()`` must be called in every process that builds or restores an ``Algorithm`` (a fresh
process, such as ``Algorithm.from_checkpoint``'s, knows no env names);
:mod:`crowdgrid.policies.train` does it for you. For each ID of :data:`crowdgrid.envs.registry.ENV_SPECS` the
creator receives RLlib's ``env_config`` (merged over the registry kwargs) and returns

* a ``gymnasium.vector.VectorEnv`` over the batched core when ``env_config`` has ``num_envs`` — what
  ``SingleAgentEnvRunner`` asks for with ``gym_env_vectorize_mode="vector_entry_point"`` (the
  default training path: robot only, humans/obstacle scripted inside the env);
* a :class:`~crowdgrid.policies.wrappers.CrowdgridParallelEnv` (``MultiAgentEnv``) over the PettingZoo
  ``ParallelEnv`` when ``env_config["multi_agent"]`` is true (humans/obstacle exposed as API agents);
* otherwise the single-robot ``gymnasium.Env`` view.

Keys starting with ``_`` in ``env_config`` are reserved for RLlib/our own bookkeeping and are not passed on.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

from crowdgrid.envs.registry import ENV_SPECS, EnvSpec, get_spec

__all__ = ["env_kwargs", "make_env", "register_rllib", "resolve"]

_RESERVED = {"num_envs", "multi_agent"}


def resolve(entry_point: str) -> Callable[..., Any]:
    """Import ``"module:attr"`` and return the attribute."""
    module, _, attr = entry_point.partition(":")
    return getattr(importlib.import_module(module), attr)


def env_kwargs(spec: EnvSpec, env_config: Mapping[str, Any] | None) -> dict[str, Any]:
    """Registry kwargs overridden by ``env_config`` (RLlib's reserved keys and ``_private`` keys removed)."""
    cfg = dict(spec.kwargs)
    for k, v in dict(env_config or {}).items():
        if k in _RESERVED or k.startswith("_"):
            continue
        cfg[k] = v
    return cfg


def make_env(env_id: str, env_config: Mapping[str, Any] | None = None) -> Any:
    """Build the env RLlib gets for ``env_id`` and ``env_config`` (see the module docstring)."""
    spec = get_spec(env_id)
    env_config = dict(env_config or {})
    kwargs = env_kwargs(spec, env_config)
    if env_config.get("multi_agent"):
        from crowdgrid.policies.wrappers import CrowdgridParallelEnv

        return CrowdgridParallelEnv(resolve(spec.parallel)(**kwargs))
    if "num_envs" in env_config:
        num_envs = int(env_config["num_envs"])
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        return resolve(spec.vector)(num_envs=num_envs, **kwargs)
    return resolve(spec.gym)(**kwargs)


def _creator(env_id: str) -> Callable[[Mapping[str, Any]], Any]:
    def create(env_config: Mapping[str, Any]) -> Any:
        return make_env(env_id, env_config)

    create.__name__ = f"create_{env_id.replace('/', '_').replace('-', '_')}"
    return create


def register_rllib(env_ids: list[str] | None = None) -> list[str]:
    """Register ``env_ids`` (default: every registry ID) with ``ray.tune.register_env``; returns the IDs."""
    from ray.tune.registry import register_env

    ids = list(ENV_SPECS) if env_ids is None else [get_spec(i).id for i in env_ids]
    for env_id in ids:
        register_env(env_id, _creator(env_id))
    return ids
