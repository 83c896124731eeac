"""Episode fingerprints of every env configuration that the golden test pins.

A fingerprint is a set of sha256 digests, one per component of a recorded episode: the full state
trajectory, the observations, the rewards, the costs, the terminations/truncations and the infos. Float
arrays are hashed through their exact bytes (dtype, shape and buffer), so any change of the arithmetic, the
order of random draws or an info value shows up. These are same-machine, same-code comparisons of our own
deterministic simulators: a digest mismatch means the behaviour changed, not that a tolerance was missed.

``tools/make_golden.py`` writes :data:`GOLDEN_FILE` from :func:`all_fingerprints`; ``test_golden.py``
recomputes and compares them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import struct
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

GOLDEN_FILE = Path(__file__).with_name("fingerprints.json")

CROWD_SCENARIOS = ("default", "rushing", "social_force", "groups", "square", "dense")
CROWD_PREDICTORS = ("cv", "learned", "truth", "none")
CROWD_UNCERTAINTIES = ("dtaci", "aci", "none")
CROWD_STEPS = 48
"""Steps of each single-env crowd episode (``max_steps``): past the first goal change (20 steps)."""
VECTOR_ENVS = 3
VECTOR_STEPS = 40
VECTOR_MAX_STEPS = 16
"""``max_steps`` of the vector-env cases: short, so every sub-env auto-resets at least twice."""

# Extra crowd configurations beyond the scenario x predictor x uncertainty grid: each exercises a code path
# of the step that the grid does not (reward variant, metrics probe, obstacles, API-driven humans, ...).
CROWD_EXTRAS: dict[str, dict[str, Any]] = {
    "crowdnavpp_reward": {"reward": "crowdnavpp"},
    "metrics": {"metrics": True},
    "metrics_truth": {"metrics": True, "predictor": "truth"},
    "aci_mean": {"aci_mode": "mean"},
    "aci_loss_seed": {"aci_loss": "seed"},
    "flat_obs": {"obs_mode": "flat"},
    "robot_visible": {"robot_visible": True},
    "faithful": {"faithful": True},
    "no_cap": {"human_pref_speed_cap": None},
    "obstacles": {"obstacles": (((-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)),)},
    "obstacles_sf": {
        "scenario": "social_force",
        "obstacles": (((-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)),),
    },
    "sf_hm": {"human_model": "sf_hm"},
    "groups_moussaid": {"scenario": "groups", "human_model": "sf", "group_model": "moussaid"},
    "human_agents": {"num_human_agents": 2},
    "few_humans": {"num_humans": 3, "max_observed_humans": 3},
    "no_humans": {"num_humans": 0, "max_observed_humans": 1},
    "predict_1": {"predict_steps": 1, "cost_predicted_steps": 1},
    "predict_8_cost_4": {"predict_steps": 8, "cost_predicted_steps": 4},
}

GRID_CASES: dict[str, dict[str, Any]] = {
    "ConstructionSite-v0": {},
    "ConstructionSiteObstacle-v0": {"obstacle": True, "p_h": 0.3, "p_o": 0.3},
    "ConstructionSiteTransport-v0": {"task": "transport"},
    "egocentric": {"obstacle": True, "p_h": 0.3, "p_o": 0.3, "egocentric": 2},
    "flat_connected": {"flat_observation": True, "connected_flags": True, "p_h": 0.5},
    "exposed": {"obstacle": True, "p_h": 0.3, "p_o": 0.3, "expose_human": True, "expose_obstacle": True},
}
GRID_EPISODES = 3
GRID_VECTOR_ENVS = 4
GRID_VECTOR_STEPS = 90


class Digest:
    """Incremental sha256 over a canonical encoding of arrays, scalars, strings and nested containers."""

    def __init__(self) -> None:
        self._h = hashlib.sha256()

    def add(self, value: Any) -> None:
        h = self._h
        if isinstance(value, np.ndarray):
            a = np.ascontiguousarray(value)
            if a.dtype == object:
                h.update(b"O" + str(a.shape).encode())
                for item in a.ravel():
                    self.add(item)
                return
            h.update(f"A{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
        elif isinstance(value, dict):
            h.update(f"D{len(value)}".encode())
            for key in sorted(value, key=str):
                self.add(str(key))
                self.add(value[key])
        elif isinstance(value, (list, tuple)):
            h.update(f"L{len(value)}".encode())
            for item in value:
                self.add(item)
        elif isinstance(value, (bool, np.bool_)):
            h.update(b"T" if value else b"F")
        elif isinstance(value, (int, np.integer)):
            h.update(f"I{int(value)}".encode())
        elif isinstance(value, (float, np.floating)):
            h.update(b"f" + struct.pack("<d", float(value)))
        elif isinstance(value, str):
            h.update(b"S" + value.encode() + b"\0")
        elif value is None:
            h.update(b"N")
        elif dataclasses.is_dataclass(value) and not isinstance(value, type):
            h.update(b"C" + type(value).__name__.encode())
            self.add({f.name: getattr(value, f.name) for f in dataclasses.fields(value)})
        else:
            raise TypeError(f"cannot fingerprint {type(value).__name__}")

    def hexdigest(self) -> str:
        return self._h.hexdigest()


class Recorder:
    """Named :class:`Digest` components of one case."""

    def __init__(self, *names: str) -> None:
        self.parts = {name: Digest() for name in names}

    def add(self, name: str, value: Any) -> None:
        self.parts[name].add(value)

    def result(self) -> dict[str, str]:
        return {name: d.hexdigest() for name, d in self.parts.items()}


_CROWD_PARTS = ("trajectory", "observations", "rewards", "costs", "dones", "infos")


def _crowd_state_arrays(state: Any) -> list[np.ndarray]:
    """Every array field of a ``CrowdState`` (the full world state), in field order."""
    out = []
    for name in type(state).__slots__:
        value = getattr(state, name)
        if isinstance(value, np.ndarray):
            out.append(value)
    return out


def _robot_policy(rng: np.random.Generator, position: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Goal-seeking with noise (reaches goals, collides, and sometimes exceeds v_pref: clipping path)."""
    d = goal - position
    n = float(np.hypot(d[0], d[1])) or 1.0
    return d / n + rng.normal(0.0, 0.6, 2)


def crowd_parallel_case(
    config: dict[str, Any], steps: int = CROWD_STEPS, seed: int = 7, *, fused: bool = True
) -> dict[str, str]:
    """Fingerprint of the PettingZoo crowd env: episodes back to back for ``steps`` steps (``fused=False``:
    the step's call-by-call path instead of its fused kernels; same digests expected)."""
    from crowdgrid.envs import sim
    from crowdgrid.envs.crowd_nav_v0 import parallel_env

    env = parallel_env(max_steps=steps, **config)
    if not fused:
        sim.set_plan(env.core_state, fused=False)
    rec = Recorder(*_CROWD_PARTS)
    policy_rng = np.random.default_rng(seed + 1000)
    obs, infos = env.reset(seed=seed)
    rec.add("observations", obs)
    rec.add("infos", infos)
    rec.add("trajectory", _crowd_state_arrays(env.core_state))
    episode = 0
    for _ in range(steps):
        s = env.core_state
        actions = {"robot_0": _robot_policy(policy_rng, s.robot_position[0], s.robot_goal[0])}
        for i, agent in enumerate(env.human_agents):
            actions[agent] = _robot_policy(policy_rng, s.position[0, i], s.goal[0, i])
        obs, rewards, terms, truncs, infos = env.step(actions)
        rec.add("observations", obs)
        rec.add("rewards", rewards)
        rec.add("costs", {a: infos[a]["cost"] for a in infos})
        rec.add("dones", [terms, truncs])
        rec.add("infos", infos)
        rec.add("trajectory", _crowd_state_arrays(env.core_state))
        if not env.agents:
            episode += 1
            obs, infos = env.reset(seed=seed + episode)
            rec.add("observations", obs)
            rec.add("infos", infos)
            rec.add("trajectory", _crowd_state_arrays(env.core_state))
    env.close()
    return rec.result()


def crowd_vector_case(config: dict[str, Any], seed: int = 11, *, fused: bool = True) -> dict[str, str]:
    """Fingerprint of the batched crowd env (NEXT_STEP auto-resets included; ``fused`` as above)."""
    from crowdgrid.envs import sim
    from crowdgrid.envs.vector import CrowdNavVectorEnv

    env = CrowdNavVectorEnv(VECTOR_ENVS, max_steps=VECTOR_MAX_STEPS, **config)
    if not fused:
        sim.set_plan(env.core_state, fused=False)
    rec = Recorder(*_CROWD_PARTS)
    policy_rng = np.random.default_rng(seed + 1000)
    obs, infos = env.reset(seed=seed)
    rec.add("observations", obs)
    rec.add("infos", infos)
    rec.add("trajectory", _crowd_state_arrays(env.core_state))
    for _ in range(VECTOR_STEPS):
        s = env.core_state
        actions = np.stack(
            [_robot_policy(policy_rng, s.robot_position[b], s.robot_goal[b]) for b in range(VECTOR_ENVS)]
        )
        obs, rewards, terms, truncs, infos = env.step(actions)
        rec.add("observations", obs)
        rec.add("rewards", rewards)
        rec.add("costs", infos["cost"])
        rec.add("dones", [terms, truncs])
        rec.add("infos", infos)
        rec.add("trajectory", _crowd_state_arrays(env.core_state))
    env.close()
    return rec.result()


def _grid_state_arrays(state: Any) -> list[np.ndarray]:
    """The grid world's full state: integer columns, float columns and the per-env random stream."""
    return [state.ints, state.floats, state.rng]


def _grid_action(rng: np.random.Generator, mask: np.ndarray) -> int:
    """Mostly a legal move, sometimes any move (the illegal-move path)."""
    legal = np.flatnonzero(mask)
    return int(rng.choice(legal if rng.random() < 0.8 else np.arange(5)))


_GRID_PARTS = ("trajectory", "observations", "rewards", "costs", "dones", "infos")


def grid_parallel_case(config: dict[str, Any], seed: int = 3) -> dict[str, str]:
    """Fingerprint of the PettingZoo grid world: ``GRID_EPISODES`` episodes, random legal actions."""
    from crowdgrid.gridworld.construction_site_v0 import parallel_env

    env = parallel_env(**config)
    rec = Recorder(*_GRID_PARTS)
    policy_rng = np.random.default_rng(seed + 1000)
    for episode in range(GRID_EPISODES):
        obs, infos = env.reset(seed=seed + episode)
        rec.add("observations", obs)
        rec.add("infos", infos)
        rec.add("trajectory", [env.state(), *_grid_state_arrays(env.grid_state)])
        while env.agents:
            actions = {}
            for agent in env.agents:
                actions[agent] = _grid_action(policy_rng, obs[agent]["action_mask"])
            obs, rewards, terms, truncs, infos = env.step(actions)
            rec.add("observations", obs)
            rec.add("rewards", rewards)
            rec.add("costs", {a: infos[a]["cost"] for a in infos})
            rec.add("dones", [terms, truncs])
            rec.add("infos", infos)
            rec.add("trajectory", [env.state(), *_grid_state_arrays(env.grid_state)])
    env.close()
    return rec.result()


def grid_vector_case(config: dict[str, Any], seed: int = 5) -> dict[str, str]:
    """Fingerprint of the batched grid world (auto-resets included)."""
    from crowdgrid.gridworld.vector import ConstructionSiteVectorEnv

    env = ConstructionSiteVectorEnv(GRID_VECTOR_ENVS, **config)
    rec = Recorder(*_GRID_PARTS)
    policy_rng = np.random.default_rng(seed + 1000)
    obs, infos = env.reset(seed=seed)
    rec.add("observations", obs)
    rec.add("infos", infos)
    for _ in range(GRID_VECTOR_STEPS):
        masks = obs["action_mask"]
        actions = np.array([_grid_action(policy_rng, m) for m in masks])
        obs, rewards, terms, truncs, infos = env.step(actions)
        rec.add("observations", obs)
        rec.add("rewards", rewards)
        rec.add("costs", infos["cost"])
        rec.add("dones", [terms, truncs])
        rec.add("infos", infos)
        rec.add("trajectory", _grid_state_arrays(env.grid_state))
    env.close()
    return rec.result()


def crowd_configs() -> Iterator[tuple[str, dict[str, Any]]]:
    """(name, keywords) of every crowd case: the full grid, then the extras."""
    for scenario, predictor, uncertainty in itertools.product(
        CROWD_SCENARIOS, CROWD_PREDICTORS, CROWD_UNCERTAINTIES
    ):
        yield (
            f"{scenario}/{predictor}/{uncertainty}",
            {"scenario": scenario, "predictor": predictor, "uncertainty": uncertainty},
        )
    yield from ((f"extra/{name}", kw) for name, kw in CROWD_EXTRAS.items())


def cases() -> Iterator[tuple[str, Callable[[], dict[str, str]]]]:
    """(case id, function computing its fingerprint) of every golden case."""
    for name, kw in crowd_configs():
        yield f"crowd/parallel/{name}", lambda kw=kw: crowd_parallel_case(kw)
    for name, kw in crowd_configs():
        if kw.get("num_human_agents"):
            continue  # the vector env drives only the robot
        yield f"crowd/vector/{name}", lambda kw=kw: crowd_vector_case(kw)
    for name, kw in GRID_CASES.items():
        yield f"grid/parallel/{name}", lambda kw=kw: grid_parallel_case(kw)
    for name, kw in GRID_CASES.items():
        if kw.get("expose_human") or kw.get("expose_obstacle"):
            continue  # the vector env drives only the robot
        yield f"grid/vector/{name}", lambda kw=kw: grid_vector_case(kw)


def readable_path_cases() -> Iterator[tuple[str, Callable[[], dict[str, str]]]]:
    """The crowd cases again, stepped by the call-by-call path (``StepPlan.fused=False``): the parity test of
    the fused kernels against the readable path compares these with the stored (fused) digests."""
    for name, kw in crowd_configs():
        yield f"crowd/parallel/{name}", lambda kw=kw: crowd_parallel_case(kw, fused=False)
    for name, kw in crowd_configs():
        if not kw.get("num_human_agents"):
            yield f"crowd/vector/{name}", lambda kw=kw: crowd_vector_case(kw, fused=False)


def all_fingerprints() -> dict[str, dict[str, str]]:
    """Every case's fingerprint, by case id."""
    return {case_id: fn() for case_id, fn in cases()}
