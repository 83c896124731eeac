"""PettingZoo adapter of the construction-site grid world (a B = 1 shell over :class:`GridCore`).

# Construction site (``crowdgrid/ConstructionSite-v0``)

## Description
A robot and a human worker must both connect to an object (the load) on a construction site, while a
moving obstacle (worker or machine) patrols waypoints. Grid world of the CONCERT collaborative-transport
seed ("Applying grid world based reinforcement learning to real world collaborative transport").
Default 10 x 10 cells including a wall border (interior 8 x 8, one cell =
0.5 m). Positions are ``(x, y)`` = (column, row), origin upper left. Every choice the paper leaves open is
marked (ours).

## Agents
``robot_0`` (learned). With ``expose_human`` / ``expose_obstacle`` also ``human_0`` / ``obstacle_0``
(Discrete(5): 0-3 move, 4 stay); otherwise they are scripted: the human follows A* (a BFS distance field)
to a free cell next to the object, random with probability ``p_h`` (uniform over left/right/up/down/stay,
ours: stay included), and connects (stays) once adjacent; the obstacle patrols ``waypoints`` (default
(8,2) -> (5,2) -> (7,4) -> (2,5) -> (3,8), looped), random with probability ``p_o``. Exposed agents share
the robot's reward (ours); an exposed human also connects automatically when adjacent, and in the
transport phase the compound moves by the scripted MoveCompound rule whatever ``human_0`` chooses.

## Observation space
``Dict({"observation": Box(0, 1, (H, W, L), float32), "action_mask": Box(0, 1, (5,), int8)})``; the same
global grid for every agent, each with its own mask. Channels (one-hot per item type; a cell may hold the
goal and a walker at once):

| channel | meaning |
|---|---|
| 0 empty | 1 where no wall and no item |
| 1 wall | wall or static clutter |
| 2 robot | robot cell |
| 3 human | human cell |
| 4 obstacle | obstacle cell (all zero when the obstacle is off) |
| 5 object | object (load) cell |
| 6 goal | goal cell (transport target) |
| 7 robot_connected | constant plane, only with ``connected_flags`` (ours) |
| 8 human_connected | constant plane, only with ``connected_flags`` (ours) |

``state()`` returns the same grid (global state, for centralised critics). With ``flat_observation``
the grid is flattened to ``(H * W * L,)`` (row-major over y, x, channel); with ``egocentric = r`` the
observation is the ``(2r + 1, 2r + 1, L)`` window centred on the robot, cells outside the grid read as
wall (ours). With ``box_observation`` the observation is that grid alone, a plain
``Box(0, 1, shape, float32)``, and the mask is only in ``infos[agent]["action_mask"]`` (for stock RLlib
modules, Stable-Baselines3 and SuperSuit; the dynamics are the same).

## Action space
``Discrete(5)``: 0 left, 1 right, 2 up, 3 down, 4 connect. Python ints, numpy integers or 0-d / size-1
integer arrays; anything else, or a value outside 0..4, raises ``ValueError`` naming the agent and value.

## Action mask
int8, 1 = legal, from the state at the start of the step: a move is masked when its target holds a wall,
the object, the obstacle or the human (or is outside the grid); connect is masked unless the object is
4-adjacent. Once connected (transport task) only 4 (hold) is legal. A masked action that is a valid index
is an illegal move: the robot stays and gets ``reward_illegal`` (ours); ``strict_masks=True`` raises
``ValueError`` instead. The mask is in the observation dict and in ``infos[agent]["action_mask"]``.

## Rewards
-0.01 per step (``reward_step``), -0.05 more for an illegal action (collision or masked move,
``reward_illegal``), +1.0 on the successful connect (``reward_connect``); transport: +1.0 when the object
reaches the goal (``reward_goal``, ours).

## Costs
``infos[agent]["cost"]`` = 1.0 on a step where the robot collides, else 0.0 (ours; Safety-Gymnasium
convention). Collision (conflict rule, ours): the robot and a moving human/obstacle propose the same target
cell, or swap cells (the robot's masked move into the item's cell while the item moves into the robot's);
neither moves. A human/obstacle whose target is a cell occupied at the start of the step does not move;
human and obstacle with the same target: the human has priority (ours).

## Termination vs truncation
Terminated when the robot connects (``task="connect"``) or when the object is on the goal
(``task="transport"``: after both are connected the human leads along a shortest path to the goal and the
object and robot follow as a chain, ours). Truncated after ``max_steps`` (default 40) steps when not
terminated (a connect on the last step is a termination). The final ``infos[agent]["episode"]`` holds
``success``, ``steps``, ``collisions``, ``masked_moves``, ``illegal`` (= collisions + masked moves) and
``return``.

## Arguments
All fields of :class:`crowdgrid.gridworld.config.GridConfig` as keywords (``width``, ``height``,
``max_steps`` (alias ``max_cycles``), ``p_h``, ``p_o``, ``obstacle``, ``waypoints``, ``layout``, ``task``,
``strict_masks``, ``render_mode`` (``"human"``, ``"ansi"``, ``"rgb_array"``), reward values,
``expose_human``, ``expose_obstacle``, ``connected_flags``, ``egocentric``, ``flat_observation``,
``box_observation``).

## Version history
- v0: initial release.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from crowdgrid.gridworld.config import GridConfig
from crowdgrid.gridworld.sim import GridCore
from crowdgrid.gridworld.state import STEP_COLLISION, STEP_MASKED, TERMINATED, TRUNCATED

__all__ = ["ConstructionSiteParallelEnv", "to_action"]

AGENT_INDEX = {"robot_0": 0, "human_0": 1, "obstacle_0": 2}


def to_action(agent: str, value: Any) -> int:
    """Validate one Discrete(5) action; ``ValueError`` naming the agent and the value."""
    if type(value) is int or type(value) is np.int64:
        if 0 <= value <= 4:
            return int(value)
        raise ValueError(f"action for {agent} must be in 0..4, got {value}")
    if isinstance(value, np.ndarray):
        if value.size != 1 or not np.issubdtype(value.dtype, np.integer):
            raise ValueError(f"action for {agent} must be an int in 0..4, got array {value!r}")
        value = value.reshape(()).item()
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"action for {agent} must be an int in 0..4, got {value!r} ({type(value).__name__})")
    a = int(value)
    if not 0 <= a <= 4:
        raise ValueError(f"action for {agent} must be in 0..4, got {a}")
    return a


class ConstructionSiteParallelEnv(ParallelEnv[str, dict[str, np.ndarray], int]):
    __doc__ = __doc__

    metadata = {
        "name": "construction_site_v0",
        "render_modes": ["human", "ansi", "rgb_array"],
        "render_fps": 4,
        "is_parallelizable": True,
    }

    def __init__(self, **config: Any) -> None:
        self.config = GridConfig.from_kwargs(**config)
        self.render_mode = self.config.render_mode
        self._core = GridCore(self.config, 1)
        agents = ["robot_0"]
        if self.config.expose_human:
            agents.append("human_0")
        if self.config.expose_obstacle:
            agents.append("obstacle_0")
        self.possible_agents = agents
        self.agents: list[str] = []
        grid = spaces.Box(0.0, 1.0, self._core.obs_shape, np.float32)
        self._box = self.config.box_observation
        self._obs_spaces = {
            a: grid
            if self._box
            else spaces.Dict({"observation": grid, "action_mask": spaces.Box(0, 1, (5,), np.int8)})
            for a in agents
        }
        self._act_spaces = {a: spaces.Discrete(5) for a in agents}
        self.state_space = spaces.Box(0.0, 1.0, self._core.obs.shape[1:], np.float32)
        self._seeded = False
        self.np_random_seed: int | None = None

    # -- spaces -----------------------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Space:
        try:
            return self._obs_spaces[agent]
        except KeyError:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}") from None

    def action_space(self, agent: str) -> spaces.Space:
        try:
            return self._act_spaces[agent]
        except KeyError:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}") from None

    # -- API --------------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None or not self._seeded:
            self.np_random, self.np_random_seed = seeding.np_random(seed)
            self._core.seed(0, self.np_random)
            self._seeded = True
        self._core.reset()
        self.agents = list(self.possible_agents)
        obs = self._observations()
        infos = {}
        for agent in self.agents:
            infos[agent] = {
                "cost": 0.0,
                "action_mask": self._core.masks[0, AGENT_INDEX[agent]].copy(),
                "collision": False,
                "masked_move": False,
            }
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def step(self, actions: dict[str, Any]):
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> int, got {type(actions).__name__}")
        if not self.agents:
            raise ValueError("step() called on a finished episode; call reset() first")
        core = self._core
        for agent, value in actions.items():
            if agent not in AGENT_INDEX or agent not in self.possible_agents:
                raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
            a = to_action(agent, value)
            idx = AGENT_INDEX[agent]
            if self.config.strict_masks and not core.masks[0, idx, a]:
                raise ValueError(
                    f"action {a} of {agent} is masked (strict_masks=True); mask {core.masks[0, idx]}"
                )
            core.actions[0, idx] = a
        if "robot_0" not in actions:
            raise ValueError("actions must contain robot_0")
        core.step(autoreset=False)
        core.actions[0, 1:] = 4
        ints = core.state.ints[0]
        terminated = bool(ints[TERMINATED])
        truncated = bool(ints[TRUNCATED])
        reward = float(core.reward[0])
        cost = float(core.cost[0])
        obs = self._observations()
        info = {"cost": cost, "collision": bool(ints[STEP_COLLISION]), "masked_move": bool(ints[STEP_MASKED])}
        if terminated or truncated:
            info["episode"] = core.episode_metrics(0)
        rewards, terms, truncs, infos = {}, {}, {}, {}
        for agent in self.agents:
            rewards[agent] = reward
            terms[agent] = terminated
            truncs[agent] = truncated
            infos[agent] = dict(info, action_mask=core.masks[0, AGENT_INDEX[agent]].copy())
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terms, truncs, infos

    def _observations(self) -> dict[str, Any]:
        core = self._core
        grid = core.view[0].reshape(core.obs_shape)
        if self._box:
            return {agent: grid.copy() for agent in self.possible_agents}
        out = {}
        for agent in self.possible_agents:
            out[agent] = {"observation": grid.copy(), "action_mask": core.masks[0, AGENT_INDEX[agent]].copy()}
        return out

    def state(self) -> np.ndarray:
        """Global state: the whole grid (H, W, L) float32, whatever ``egocentric`` or ``flat_observation``."""
        return self._core.obs[0].copy()

    @property
    def grid_state(self):
        """The core's :class:`~crowdgrid.gridworld.state.GridState` (B = 1), for viewers and planners."""
        return self._core.state

    def render(self):
        from crowdgrid.gridworld.viewer import render_mode_frame

        return render_mode_frame(self._core.state, self.render_mode)

    def close(self) -> None:
        pass
