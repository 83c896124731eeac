"""The one table of crowdgrid environment IDs.

Every ID maps to string entry points (so importing this module imports no simulator, Ray or torch) and to
the keyword arguments that select its configuration. The Gymnasium and PettingZoo registrations are generated
from :data:`ENV_SPECS` by :func:`register_all`, which importing ``crowdgrid.envs`` or ``crowdgrid.gridworld``
calls; the RLlib registration is generated from the same table inside ``crowdgrid.policies`` (only there is
Ray imported).

Four creators per ID:

* ``parallel``: a PettingZoo ``ParallelEnv`` factory (``pettingzoo.make("parallel", id)``);
* ``aec``: the PettingZoo AEC factory (``pettingzoo.make("aec", id)``);
* ``gym``: the single-robot ``gymnasium.Env`` view (``gymnasium.make(id)``);
* ``vector``: the batched core behind a ``gymnasium.vector.VectorEnv``
  (``gymnasium.make_vec(id, num_envs=B, vectorization_mode="vector_entry_point")``).

Other codebases need no import of ours: ``gymnasium.make("crowdgrid.envs:crowdgrid/CrowdNav-v0")`` imports
``crowdgrid.envs`` (which registers every ID) and then makes the env.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["ENV_SPECS", "EnvSpec", "get_spec", "register_all"]

_GRID = "crowdgrid.gridworld"
_CROWD = "crowdgrid.envs"


@dataclass(frozen=True, slots=True)
class EnvSpec:
    """One registered environment."""

    id: str
    """Versioned ID, ``crowdgrid/<Name>-v<N>``."""
    parallel: str
    """``module:attr`` of the PettingZoo ParallelEnv factory."""
    aec: str
    """``module:attr`` of the PettingZoo AEC factory."""
    gym: str
    """``module:attr`` of the single-robot ``gymnasium.Env`` class."""
    vector: str
    """``module:attr`` of the batched ``gymnasium.vector.VectorEnv`` class (takes ``num_envs``)."""
    kwargs: dict[str, Any] = field(default_factory=dict)
    """Configuration keyword arguments passed to every creator."""
    max_episode_steps: int | None = None
    """Episode step limit (the env truncates itself; recorded for Gymnasium's spec)."""
    family: str = ""
    """``"gridworld"`` or ``"crowd"``: which RLlib module/metrics apply."""


def _spec(family: str, package: str, module: str, gym: str, vector: str, id_: str, kwargs: dict) -> EnvSpec:
    """The spec of ``id_``: its package's ``<module>:parallel_env`` / ``:env`` and ``single_agent:<gym>`` /
    ``vector:<vector>`` classes."""
    return EnvSpec(
        id=id_,
        parallel=f"{package}.{module}:parallel_env",
        aec=f"{package}.{module}:env",
        gym=f"{package}.single_agent:{gym}",
        vector=f"{package}.vector:{vector}",
        kwargs=kwargs,
        max_episode_steps=None,
        family=family,
    )


def _grid(id_: str, **kwargs: Any) -> EnvSpec:
    return _spec(
        "gridworld",
        _GRID,
        "construction_site_v0",
        "ConstructionSiteEnv",
        "ConstructionSiteVectorEnv",
        id_,
        kwargs,
    )


def _crowd(id_: str, **kwargs: Any) -> EnvSpec:
    return _spec("crowd", _CROWD, "crowd_nav_v0", "CrowdNavEnv", "CrowdNavVectorEnv", id_, kwargs)


ENV_SPECS: dict[str, EnvSpec] = {
    s.id: s
    for s in (
        # 10x10 construction site (8x8 interior), robot + A* human (p_h = 0), no moving obstacle,
        # task "connect", 40-step limit: the seed's base configuration.
        _grid("crowdgrid/ConstructionSite-v0"),
        # Same site with the waypoint-patrolling obstacle and p_h = p_o = 0.3: the seed's hardest setting.
        _grid("crowdgrid/ConstructionSiteObstacle-v0", obstacle=True, p_h=0.3, p_o=0.3),
        # Connect, then the human guides the compound (human-object-robot) to the goal (MoveCompound).
        _grid("crowdgrid/ConstructionSiteTransport-v0", task="transport"),
        # One holonomic robot among 20 ORCA humans, circle crossing in a 12 m x 12 m arena, dt 0.25 s,
        # 200 steps (50 s): the CrowdNav++ / GenSafeNav setting (seed paper Table I, in distribution).
        _crowd("crowdgrid/CrowdNav-v0", scenario="default"),
        # OOD: 16 ORCA humans + 4 "rushing" humans (2.0 m/s, uncapped, do not yield) -- our definition.
        _crowd("crowdgrid/CrowdNavRushing-v0", scenario="rushing"),
        # OOD: 20 humans driven by the CrowdNav social-force model (A=2, B=1, KI=1) -- Table II "SF".
        _crowd("crowdgrid/CrowdNavSF-v0", scenario="social_force"),
        # OOD: ORCA humans in cohesive groups of 2-4 walking line-abreast to a shared goal -- our definition.
        _crowd("crowdgrid/CrowdNavGroups-v0", scenario="groups"),
        # CrowdNav square crossing (W = 10 m), 20 ORCA humans.
        _crowd("crowdgrid/CrowdNavSquare-v0", scenario="square"),
        # Dense crowd after IGP: round(64*rho) humans wandering in [-4, 4]^2, robot (-3,0) -> (3,0),
        # humans see the robot; default density 0.5 people/m^2.
        _crowd("crowdgrid/CrowdNavDense-v0", scenario="dense"),
    )
}


def get_spec(env_id: str) -> EnvSpec:
    """Return the spec of ``env_id``; ``ValueError`` listing the known IDs if it is unknown."""
    try:
        return ENV_SPECS[env_id]
    except KeyError:
        known = ", ".join(sorted(ENV_SPECS))
        raise ValueError(f"unknown env id {env_id!r}; known ids: {known}") from None


def register_all() -> None:
    """Register every ID with Gymnasium and PettingZoo (idempotent, cheap: string entry points)."""
    import gymnasium
    import pettingzoo

    for spec in ENV_SPECS.values():
        if spec.id not in gymnasium.registry:
            gymnasium.register(
                id=spec.id,
                entry_point=spec.gym,
                vector_entry_point=spec.vector,
                kwargs=dict(spec.kwargs),
                max_episode_steps=spec.max_episode_steps,
                disable_env_checker=False,
            )
        for env_type in ("parallel", "aec"):
            registry = pettingzoo.parallel_registry if env_type == "parallel" else pettingzoo.aec_registry
            if spec.id not in registry:
                pettingzoo.register(
                    env_type, spec.id, entry_point=getattr(spec, env_type), kwargs=dict(spec.kwargs)
                )
