"""Same seed, same episode: grid-world episodes hashed against hashes stored from the (H*W)^2 next-hop table
implementation, so the on-demand distance fields that replaced it provably give the same moves.

Each config runs seeded episodes of the PettingZoo env and of the vector env (B = 3, auto-reset) with a
seeded masked-random robot; the hash covers observations, masks, rewards, costs and the full int state.
Regenerate (only on a deliberate dynamics change, with an env version bump):
``python tests/gridworld/test_grid_episode_hashes.py --write``.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from crowdgrid.gridworld import construction_site_v0
from crowdgrid.gridworld.vector import ConstructionSiteVectorEnv

HASH_FILE = Path(__file__).parent / "data" / "episode_hashes.json"

CLUTTERED = """
##########
#....#...#
#.##.#.#.#
#.#..#.#.#
#.#.##.#.#
#...#..#.#
###.#.##.#
#.....#..#
#.###....#
##########
"""

CONFIGS: dict[str, dict] = {
    "default": {},
    "obstacle": {"obstacle": True},
    "obstacle_random": {"obstacle": True, "p_h": 0.3, "p_o": 0.3},
    "transport": {"task": "transport", "obstacle": True, "max_steps": 80},
    "cluttered": {"layout": CLUTTERED, "obstacle": True, "waypoints": ((8, 1), (1, 7), (6, 5)), "p_h": 0.1},
    "wide": {"width": 17, "height": 12, "obstacle": True, "waypoints": ((3, 3), (14, 8), (8, 2)), "p_o": 0.2},
    "egocentric_flags": {"egocentric": 3, "connected_flags": True, "p_h": 0.5},
}


def _masked_choice(rng: np.random.Generator, mask: np.ndarray) -> int:
    legal = np.flatnonzero(mask)
    return int(rng.choice(legal)) if legal.size else 4


def parallel_hash(config: dict, episodes: int = 6) -> str:
    h = hashlib.sha256()
    env = construction_site_v0.parallel_env(**config)
    rng = np.random.default_rng(7)
    for ep in range(episodes):
        obs, _ = env.reset(seed=100 + ep)
        while env.agents:
            h.update(obs["robot_0"]["observation"].tobytes())
            h.update(obs["robot_0"]["action_mask"].tobytes())
            h.update(env.grid_state.ints.tobytes())
            obs, rew, term, trunc, info = env.step(
                {"robot_0": _masked_choice(rng, obs["robot_0"]["action_mask"])}
            )
            h.update(np.float64(rew["robot_0"]).tobytes())
            h.update(np.float64(info["robot_0"]["cost"]).tobytes())
        h.update(env.grid_state.ints.tobytes())
    return h.hexdigest()


def vector_hash(config: dict, steps: int = 240) -> str:
    h = hashlib.sha256()
    env = ConstructionSiteVectorEnv(3, **config)
    rng = np.random.default_rng(11)
    obs, _ = env.reset(seed=5)
    for _ in range(steps):
        actions = np.array([_masked_choice(rng, m) for m in obs["action_mask"]], dtype=np.int64)
        obs, rew, term, trunc, _ = env.step(actions)
        for part in (obs["observation"], obs["action_mask"], rew, term, trunc, env.grid_state.ints):
            h.update(np.ascontiguousarray(part).tobytes())
    return h.hexdigest()


def all_hashes() -> dict[str, dict[str, str]]:
    return {name: {"parallel": parallel_hash(c), "vector": vector_hash(c)} for name, c in CONFIGS.items()}


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_episode_hashes_match_stored(name):
    stored = json.loads(HASH_FILE.read_text())[name]
    assert parallel_hash(CONFIGS[name]) == stored["parallel"], name
    assert vector_hash(CONFIGS[name]) == stored["vector"], name


if __name__ == "__main__":
    if "--write" in sys.argv:
        HASH_FILE.write_text(json.dumps(all_hashes(), indent=2) + "\n")
        print(f"wrote {HASH_FILE}")
    else:
        print(json.dumps(all_hashes(), indent=2))
