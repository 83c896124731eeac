"""Calibrated action sets for any construction-site policy that gives action scores (CPNAV's conformal layer).

After Chen, Zeng, Nishino and Dixit, *CPNAV: Calibrated Vision–Language Navigation for Object-Goal Search
in Unseen Environments* (Sec. IV-E, IV-F), moved from VLM scores on a navigation graph to the grid world:

* **Scores** s(x) ∈ [0, 1]⁵ over the robot's actions (left, right, up, down, connect): any object with
  ``scores(observation) -> (5,)``, e.g. the trained PPO's action probabilities
  (:class:`crowdgrid.policies.calibrated.ModuleScorer`) or :class:`HeuristicScorer` here.
* **Oracle actions** A*(x) (:func:`oracle_actions`): ``connect`` when it is legal, else the legal moves that
  start a shortest path to a free cell next to the object over the cells that the walls, the object and
  the human's and the obstacle's *next* cells leave free, and do not step into one of those next cells.
  The next cells are what the human's A* rule and the obstacle's patrol give this step (a look-ahead copy
  of the env with p_h = p_o = 0, the robot standing still). A state without such a move has no oracle
  action and is not used for calibration (the guarantee is over states that have one).
* **Non-conformity score** (CPNAV eq. 11 with an oracle set): E = 1 − max_{a ∈ A*(x)} s(x)_a.
* **Calibration** (eqs. 12–13): on n i.i.d. states (one uniformly drawn state per independent episode, so
  the scores are exchangeable), q̂ = E_(n+1−v) with v from
  :func:`crowdgrid.envs.conformal.beta_adjusted_alpha`: with probability ≥ 1 − δ over the calibration
  draw, a fresh state's set C(x) = {a : s(x)_a ≥ 1 − q̂} holds an oracle action with probability ≥ 1 − α.
  CPNAV's "δ = 0.99" is its confidence; δ here is the failure probability (0.01 for the same claim).
* **Online** (eq. 14 and the tree search of Sec. IV-C, IV-F; :class:`CalibratedPolicy`): the robot keeps a
  search tree over the cells it has visited (a node per cell, as CPNAV's nodes are places; its parent is
  the cell it was first entered from) and, per node, the actions already tried there. It executes the
  highest-scoring untried action of C(x); when none is left it *backtracks*: it moves to the parent cell.
  Deviations, since the grid has no turn-around action and no free in-place wait: at the root, or when
  the move to the parent is masked, it takes the highest-scoring legal action and clears that node's tried
  set; a legal ``connect`` is always in the set when the scorer gives it the top score.

Numpy only (no torch, no Ray); :func:`compare` plays the greedy, the uncalibrated tree-search and the
calibrated policies on the same episodes.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from crowdgrid.agents.astar_human import DX, DY, bfs_field
from crowdgrid.envs.conformal import SplitConformal
from crowdgrid.gridworld.sim import P_H, P_O
from crowdgrid.gridworld.state import BX, BY, HX, HY, OX, OY, RX, RY

__all__ = [
    "ActionScorer",
    "CalibratedPolicy",
    "CalibrationSet",
    "HeuristicScorer",
    "calibrate",
    "collect_states",
    "compare",
    "next_cells",
    "oracle_actions",
]

CONNECT = 4
_UNREACHABLE = 32767


class ActionScorer(Protocol):
    """Anything that maps an observation dict to action scores in [0, 1] (shape (5,))."""

    def scores(self, observation: dict) -> np.ndarray: ...


def _base(env: Any) -> Any:
    return getattr(env, "unwrapped", env)


def next_cells(env: Any) -> tuple[tuple[int, int], tuple[int, int] | None]:
    """Where the human and the obstacle (None without one) will be after this step by their deterministic
    rules, the robot standing still: one step of a deep copy of the env with p_h = p_o = 0."""
    base = _base(env)
    ints = base.grid_state.ints[0]
    look = copy.deepcopy(base)
    look._core.params[P_H] = 0.0
    look._core.params[P_O] = 0.0
    look._core.actions[0, 0] = _masked_move(base)
    look._core.step(autoreset=False)
    after = look.grid_state.ints[0]
    human = (int(after[HX]), int(after[HY]))
    obstacle = (int(after[OX]), int(after[OY])) if int(ints[OX]) >= 0 else None
    return human, obstacle


def _masked_move(base: Any) -> int:
    """An action that leaves the robot where it is: a masked ``connect`` (no swap can be declared), else a
    masked move."""
    mask = base._core.masks[0, 0]
    for a in (CONNECT, 0, 1, 2, 3):
        if not mask[a]:
            return a
    return CONNECT  # all five legal cannot happen: the object next to the robot blocks one move


def oracle_actions(env: Any) -> list[int]:
    """The oracle set A*(x) of the env's current state (see the module docstring); [] if it is empty."""
    base = _base(env)
    mask = base._core.masks[0, 0]
    if mask[CONNECT]:
        return [CONNECT]
    ints = base.grid_state.ints[0]
    walls = base.grid_state.site.walls
    human, obstacle = next_cells(env)
    blocked = {human} | ({obstacle} if obstacle is not None else set())
    rx, ry, bx, by = int(ints[RX]), int(ints[RY]), int(ints[BX]), int(ints[BY])
    passable = (1 - walls).astype(np.uint8)
    passable[by, bx] = 0
    for x, y in blocked:
        passable[y, x] = 0
    passable[ry, rx] = 1
    sources = np.array([(bx + DX[a], by + DY[a]) for a in range(4)], dtype=np.int64)
    dist = np.empty(passable.shape, dtype=np.int16)
    bfs_field(passable, sources, dist)
    moves = []
    for a in range(4):
        tx, ty = rx + DX[a], ry + DY[a]
        if mask[a] and (tx, ty) not in blocked and dist[ty, tx] < _UNREACHABLE:
            moves.append((int(dist[ty, tx]), a))
    if not moves:
        return []
    best = min(d for d, _ in moves)
    return [a for d, a in moves if d == best]


def nonconformity(scores: np.ndarray, oracle: Sequence[int]) -> float:
    """E = 1 − max over the oracle actions of their score (CPNAV eq. 11)."""
    return 1.0 - float(np.max(np.asarray(scores, dtype=np.float64)[list(oracle)]))


@dataclass
class HeuristicScorer:
    """Softmax over the legal actions of −(BFS steps to a cell next to the object after the move)/T, where
    the BFS sees only the walls, the object and the human's and obstacle's *current* cells (no look-ahead);
    a legal ``connect`` scores as distance −1. Reads the global observation grid."""

    temperature: float = 1.0

    def __post_init__(self) -> None:
        if not (isinstance(self.temperature, (int, float)) and self.temperature > 0):
            raise ValueError(f"temperature must be a number > 0, got {self.temperature!r}")

    def scores(self, observation: dict) -> np.ndarray:
        grid = np.asarray(observation["observation"])
        mask = np.asarray(observation["action_mask"])
        if grid.ndim != 3 or grid.shape[2] < 6:
            raise ValueError(f"HeuristicScorer needs the global (H, W, L) grid observation, got {grid.shape}")
        logits = np.full(5, -np.inf)
        if mask[CONNECT]:
            logits[CONNECT] = 1.0 / self.temperature
        robot = _cell(grid, 2)
        obj = _cell(grid, 5)
        if robot is not None and obj is not None:
            passable = ((grid[:, :, 1] < 0.5) & (grid[:, :, 5] < 0.5)).astype(np.uint8)
            for channel in (3, 4):
                c = _cell(grid, channel)
                if c is not None:
                    passable[c[1], c[0]] = 0
            sources = np.array([(obj[0] + DX[a], obj[1] + DY[a]) for a in range(4)], dtype=np.int64)
            dist = np.empty(passable.shape, dtype=np.int16)
            bfs_field(passable, sources, dist)
            for a in range(4):
                if mask[a]:
                    d = dist[robot[1] + DY[a], robot[0] + DX[a]]
                    logits[a] = -(float(d) if d < _UNREACHABLE else 100.0) / self.temperature
        if not np.isfinite(logits).any():
            return np.full(5, 0.2)
        z = np.exp(logits - logits[np.isfinite(logits)].max())
        return z / z.sum()


def _cell(grid: np.ndarray, channel: int) -> tuple[int, int] | None:
    ys, xs = np.nonzero(grid[:, :, channel] > 0.5)
    return (int(xs[0]), int(ys[0])) if len(xs) else None


@dataclass
class CalibrationSet:
    """States drawn for calibration or testing: one per episode, with their scores and oracle sets."""

    scores: np.ndarray  # (n, 5) action scores s(x)
    oracle: list[list[int]]  # A*(x) per state (non-empty)
    nonconformity: np.ndarray  # (n,) E = 1 − max_{A*} s
    episodes: int = 0  # episodes played to draw them (states without an oracle action are skipped)


def collect_states(
    make_env: Callable[[], Any],
    scorer: ActionScorer,
    n: int,
    seeds: Sequence[int],
    *,
    rng: np.random.Generator,
    behaviour: Callable[[dict, np.ndarray], int] | None = None,
) -> CalibrationSet:
    """Draw ``n`` states, one per episode (reset seeds taken in order from ``seeds``): play the episode with
    the deterministic ``behaviour`` (default: the scorer's greedy action), replay it to one of its decision
    steps drawn uniformly with ``rng``, keep that state if it has an oracle action. ``ValueError`` if
    ``seeds`` runs out first."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    act = behaviour or (lambda obs, s: int(np.argmax(s)))
    env = make_env()
    scores, oracles, es = [], [], []
    used = 0

    def run(seed: int, stop_at: int | None) -> int:
        """Play to decision step ``stop_at`` (None: to the end); returns the number of decisions made."""
        obs, _ = env.reset(seed=seed)
        t, done = 0, False
        while not done:
            s = np.asarray(scorer.scores(obs), dtype=np.float64)
            if t == stop_at:
                oracle = oracle_actions(env)
                if oracle:
                    scores.append(s)
                    oracles.append(oracle)
                    es.append(nonconformity(s, oracle))
                return t
            obs, _, terminated, truncated, _ = env.step(act(obs, s))
            done = terminated or truncated
            t += 1
        return t

    try:
        for seed in seeds:
            if len(es) >= n:
                break
            used += 1
            length = run(int(seed), None)  # the behaviour is deterministic: the replay is the same episode
            run(int(seed), int(rng.integers(length)))
    finally:
        env.close()
    if len(es) < n:
        raise ValueError(f"only {len(es)} of {n} states from {used} episodes: give more seeds")
    return CalibrationSet(np.array(scores), oracles, np.array(es), used)


def calibrate(scores: np.ndarray, alpha: float, delta: float | None = 0.01) -> SplitConformal:
    """Split-conformal threshold on non-conformity ``scores`` (Beta-corrected unless ``delta`` is None)."""
    return SplitConformal().fit(np.asarray(scores), alpha, delta)


def coverage(threshold: float, states: CalibrationSet) -> float:
    """Share of ``states`` whose set C(x) = {a : s_a ≥ 1 − q̂} holds an oracle action."""
    return float(np.mean(states.nonconformity <= threshold))


@dataclass
class _Node:
    parent: tuple[int, int] | None
    tried: set[int] = field(default_factory=set)


class CalibratedPolicy:
    """CPNAV's online rule with backtracking over a scorer (see the module docstring).

    ``threshold`` q̂: the set is {a legal : s_a ≥ 1 − q̂}; q̂ ≥ 1 admits every legal action (the
    uncalibrated tree search). ``act(observation, position)`` takes the robot's cell ``(x, y)``.
    """

    def __init__(self, scorer: ActionScorer, threshold: float) -> None:
        if not isinstance(threshold, (int, float)) or math.isnan(threshold):
            raise ValueError(f"threshold must be a number, got {threshold!r}")
        self.scorer = scorer
        self.threshold = float(threshold)
        self.backtracks = 0
        """Backtracking moves taken since the last :meth:`reset`."""
        self.empty_sets = 0
        """Decisions at which no untried action of the set was left (backtrack or fallback)."""
        self._nodes: dict[tuple[int, int], _Node] = {}
        self._last: tuple[int, int] | None = None

    def reset(self, seed: int | None = None) -> None:
        self._nodes.clear()
        self._last = None
        self.backtracks = 0
        self.empty_sets = 0

    def action_set(self, scores: np.ndarray, mask: np.ndarray) -> list[int]:
        """C(x): the legal actions whose score clears 1 − q̂, best first."""
        cut = 1.0 - self.threshold
        keep = [a for a in range(5) if mask[a] and scores[a] >= cut]
        return sorted(keep, key=lambda a: (-scores[a], a))

    def act(self, observation: dict, position: tuple[int, int]) -> int:
        scores = np.asarray(self.scorer.scores(observation), dtype=np.float64)
        mask = np.asarray(observation["action_mask"])
        here = (int(position[0]), int(position[1]))
        node = self._nodes.get(here)
        if node is None:
            node = self._nodes[here] = _Node(parent=self._last if self._last != here else None)
        self._last = here
        untried = [a for a in self.action_set(scores, mask) if a not in node.tried]
        if untried:
            node.tried.add(untried[0])
            return untried[0]
        self.empty_sets += 1
        if node.parent is not None:
            dx, dy = node.parent[0] - here[0], node.parent[1] - here[1]
            for a in range(4):
                if (DX[a], DY[a]) == (dx, dy) and mask[a]:
                    self.backtracks += 1
                    return a
        node.tried.clear()  # root, or the way back is blocked: start over from here
        legal = [a for a in range(5) if mask[a]]
        if not legal:
            return CONNECT
        return max(legal, key=lambda a: (scores[a], -a))


def _shortest_steps(base: Any) -> int:
    """Steps of the shortest connect from the reset state (moves over the static site, plus connect)."""
    ints = base.grid_state.ints[0]
    walls = base.grid_state.site.walls
    passable = (1 - walls).astype(np.uint8)
    passable[int(ints[BY]), int(ints[BX])] = 0
    sources = np.array([(int(ints[BX]) + DX[a], int(ints[BY]) + DY[a]) for a in range(4)], dtype=np.int64)
    dist = np.empty(passable.shape, dtype=np.int16)
    bfs_field(passable, sources, dist)
    d = int(dist[int(ints[RY]), int(ints[RX])])
    return d + 1 if d < _UNREACHABLE else 1


def play(make_env: Callable[[], Any], policy: Any, seeds: Sequence[int]) -> list[dict[str, float]]:
    """One episode per reset seed; ``policy`` is a :class:`CalibratedPolicy` or has ``scores`` (then it
    acts greedily). Records: success, steps, illegal, collisions, shortest, backtracks."""
    env = make_env()
    records = []
    try:
        for seed in seeds:
            obs, _ = env.reset(seed=int(seed))
            base = _base(env)
            if hasattr(policy, "reset"):
                policy.reset(seed=int(seed))
            shortest = _shortest_steps(base)
            done, info = False, {}
            while not done:
                ints = base.grid_state.ints[0]
                if isinstance(policy, CalibratedPolicy):
                    a = policy.act(obs, (int(ints[RX]), int(ints[RY])))
                else:
                    a = int(np.argmax(policy.scores(obs)))
                obs, _, terminated, truncated, info = env.step(a)
                done = terminated or truncated
            ep = info["episode"]
            records.append(
                {
                    "seed": int(seed),
                    "success": float(ep["success"]),
                    "steps": float(ep["steps"]),
                    "illegal": float(ep["illegal"]),
                    "collisions": float(ep["collisions"]),
                    "shortest": float(shortest),
                    "backtracks": float(getattr(policy, "backtracks", 0)),
                }
            )
    finally:
        env.close()
    return records


def compare(
    make_env: Callable[[], Any],
    scorer: ActionScorer,
    threshold: float,
    seeds: Sequence[int],
    budgets: Sequence[int] = (10, 20, 40),
) -> dict[str, dict[str, Any]]:
    """Greedy, uncalibrated tree search (q̂ = 1: every legal action admissible) and calibrated tree search
    (q̂ = ``threshold``) on the same episodes: success, SPL (success × shortest / max(shortest, steps)),
    illegal moves and steps to connect, and success / SPL within each step budget, with 95 % CIs."""
    from crowdgrid.envs.stats import mean_ci, proportion_ci

    policies = {
        "greedy (no calibration)": scorer,
        "tree search, uncalibrated": CalibratedPolicy(scorer, 1.0),
        f"tree search, calibrated (q̂ = {threshold:.3f})": CalibratedPolicy(scorer, threshold),
    }
    out: dict[str, dict[str, Any]] = {}
    for name, policy in policies.items():
        recs = play(make_env, policy, seeds)
        n = len(recs)
        succ = np.array([r["success"] for r in recs])
        steps = np.array([r["steps"] for r in recs])
        spl = succ * np.array([r["shortest"] / max(r["shortest"], r["steps"]) for r in recs])
        row: dict[str, Any] = {
            "episodes": n,
            "success": proportion_ci(succ.sum(), n),
            "spl": mean_ci(spl),
            "illegal": mean_ci([r["illegal"] for r in recs]),
            "steps_to_connect": mean_ci(steps[succ > 0.5]),
            "backtracks": mean_ci([r["backtracks"] for r in recs]),
        }
        for b in budgets:
            within = (succ > 0.5) & (steps <= b)
            row[f"success<={b}"] = proportion_ci(within.sum(), n)
            row[f"spl<={b}"] = mean_ci(np.where(within, spl, 0.0))
        out[name] = row
    return out
