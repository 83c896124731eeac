"""ORCA one-step parity against RVO2 (``pyrvo``, a pybind11 binding of RVO2 2.0).

Each step of a pyrvo simulation, pyrvo's own (float32) state, per-agent parameters and preferred velocities
are fed to both implementations and the new velocities compared (RVO2's ``do_step`` also moves the agents, so
the comparison always starts from the state read back before the step). Whole trajectories are never compared
(ORCA crowds are chaotic: branch choices flip on tiny float differences).

Tolerances, pooled over all agent-steps of a scenario:

* ≤ 20 agents: |Δv| ≤ 1e-5 m/s in ≥ 99.9 % of agent-steps. |Δv| ≤ 1e-4 in *all* agent-steps where ORCA is
  feasible (RVO2's velocity satisfies all of its own ORCA lines, i.e. LP2 succeeded). Where it is infeasible
  (LP3, dense or overlapping agents) RVO2's float32 LP3 sometimes keeps an earlier iterate ("should in
  principle not happen ... due to floating point error", Agent.cc) or lands elsewhere on a flat optimum; there
  we require the LP3 objective (the largest violation of RVO2's own lines) to agree within 5e-4 m/s, and
  |Δv| ≤ 1e-4 in ≥ 98 % of those agent-steps.
* 40 agents: ≤ 0.05 % of agent-steps above 1e-4, and identical neighbour sets.

Excluded from the velocity comparison, and checked for finiteness instead: agent-steps where RVO2 builds a NaN
line (coincident centres with equal velocities: RVO2 normalises a zero vector; we separate the pair).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

pyrvo = pytest.importorskip("pyrvo")

from crowdgrid.agents.orca import orca_step, prepare_obstacles  # noqa: E402

DT = 0.25
TAU = 5.0
MARGIN = 0.16  # 0.01 + safety space 0.15: the test passes physical radii = r̂ − 0.16 to our kernel


def f32(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float32).astype(np.float64)


# RVO2's Blocks example obstacles (counter-clockwise squares).
BLOCKS = [
    np.array(o, dtype=float)
    for o in (
        [(-10, 40), (-40, 40), (-40, 10), (-10, 10)],
        [(10, 40), (10, 10), (40, 10), (40, 40)],
        [(10, -40), (40, -40), (40, -10), (10, -10)],
        [(-10, -40), (-10, -10), (-40, -10), (-40, -40)],
    )
]

# Polygons whose obstacle tree needs edge splits, with a non-convex (L-shaped) one and a two-sided segment.
SPLIT_POLYGONS = [
    np.array([(-1, -1), (1, -1), (1, 1), (-1, 1)], dtype=float),
    np.array([(-3, 0.5), (3, 0.2)], dtype=float),
    np.array([(2, 2), (4, 3), (2.5, 4)], dtype=float),
    np.array([(0, -4), (1.5, -3), (-1.5, -2.5)], dtype=float),
    np.array([(-5, 2), (-3, 2), (-3, 2.8), (-4.2, 2.8), (-4.2, 4.5), (-5, 4.5)], dtype=float),
]


class Scenario:
    """A pyrvo simulation with per-agent parameters, stepped while both implementations are compared."""

    def __init__(self, start, goal, r_hat, max_speed, neighbor_dist, max_neighbors, obstacles=(), cap=1.0):
        self.sim = pyrvo.RVOSimulator()
        self.sim.set_time_step(DT)
        for poly in obstacles:
            self.sim.add_obstacle([tuple(map(float, v)) for v in poly])
        if obstacles:
            self.sim.process_obstacles()
        self.obstacles = list(obstacles) or None
        self.n = len(start)
        self.goal = np.asarray(goal, dtype=float)
        self.r_hat = f32(r_hat)
        self.max_speed = f32(max_speed)
        self.neighbor_dist = f32(neighbor_dist)
        self.max_neighbors = np.asarray(max_neighbors, dtype=np.int64)
        self.cap = cap
        for i in range(self.n):
            self.sim.add_agent(
                tuple(map(float, start[i])),
                float(self.neighbor_dist[i]),
                int(self.max_neighbors[i]),
                TAU,
                TAU,
                float(self.r_hat[i]),
                float(self.max_speed[i]),
                (0.0, 0.0),
            )

    def positions(self) -> np.ndarray:
        return np.array([self.sim.get_agent_position(i).to_tuple() for i in range(self.n)])

    def velocities(self) -> np.ndarray:
        return np.array([self.sim.get_agent_velocity(i).to_tuple() for i in range(self.n)])

    def lines(self, i: int) -> np.ndarray:
        k = self.sim.get_agent_num_orca_lines(i)
        rows = [self.sim.get_agent_orca_line(i, m) for m in range(k)]
        return np.array([[*d, *p] for d, p in rows], dtype=float).reshape(-1, 4)

    def step(self, rng: np.random.Generator, overlap_p: float, stop_p: float):
        """One compared step; returns (|Δv| (n,), feasible (n,), lp3 objective gap (n,), degenerate (n,))."""
        pos = self.positions()
        if rng.random() < overlap_p:  # push one agent into another (collision case), sometimes exactly
            i, j = rng.choice(self.n, 2, replace=False)
            if rng.random() < 0.1:
                pos[i] = pos[j]
            else:
                a = rng.uniform(0, 2 * np.pi)
                pos[i] = pos[j] + rng.uniform(0, 1) * (self.r_hat[i] + self.r_hat[j]) * np.array(
                    [np.cos(a), np.sin(a)]
                )
            pos = f32(pos)
            self.sim.set_agent_position(int(i), tuple(pos[i]))
        vel = self.velocities()
        to_goal = self.goal - pos
        dist = np.linalg.norm(to_goal, axis=1, keepdims=True)
        cap = self.max_speed[:, None] if self.cap is None else self.cap
        pref = np.where(
            dist < self.r_hat[:, None], 0.0, to_goal / np.maximum(dist, 1e-12) * np.minimum(dist, cap)
        )
        pref[rng.random(self.n) < stop_p] = 0.0  # agents at their goal
        pref = f32(pref)
        for i in range(self.n):
            self.sim.set_agent_pref_velocity(i, tuple(pref[i]))
        one = np.ones((1, self.n), dtype=bool)
        ours = orca_step(
            pos[None],
            vel[None],
            (self.r_hat - MARGIN)[None],
            pref[None],
            self.max_speed[None],
            self.neighbor_dist[None],
            self.max_neighbors[None],
            one,
            one,
            one,
            np.full((1, self.n), -1),
            time_horizon=TAU,
            time_horizon_obst=TAU,
            dt=DT,
            obstacles=self.obstacles,
        )[0]
        self.sim.do_step()
        ref = self.velocities()
        assert np.all(np.isfinite(ours))
        err = np.linalg.norm(ours - ref, axis=1)
        feasible = np.zeros(self.n, dtype=bool)
        degenerate = np.zeros(self.n, dtype=bool)
        gap = np.zeros(self.n)
        for i in range(self.n):
            L = self.lines(i)
            degenerate[i] = bool(np.isnan(L).any())
            if len(L) == 0:
                feasible[i] = True
                continue

            finite = L[np.isfinite(L).all(axis=1)]

            def violation(v, L=finite):
                if len(L) == 0:
                    return -np.inf
                return np.max(L[:, 0] * (L[:, 3] - v[1]) - L[:, 1] * (L[:, 2] - v[0]))

            feasible[i] = violation(ref[i]) <= 1e-5
            gap[i] = abs(violation(ours[i]) - violation(ref[i]))
        return err, feasible, gap, degenerate


def circle_crossing(rng, n):
    theta = rng.uniform(0, 2 * np.pi, n)
    start = 6 * np.sqrt(2) * np.stack([np.cos(theta), np.sin(theta)], 1) + rng.uniform(-1, 1, (n, 2))
    r = rng.uniform(0.3, 0.5, n)
    return Scenario(
        start, -start, r + MARGIN, rng.uniform(0.5, 1.5, n), rng.uniform(5, 10, n), np.full(n, n - 1)
    )


def blocks(rng, n):
    start = []
    for sx in (1, -1):
        for sy in (1, -1):
            for k in range(n // 4):
                start.append(
                    np.array([sx * (55 + 10 * (k % 3)), sy * (55 + 10 * (k // 3))]) + rng.uniform(-1, 1, 2)
                )
    start = np.array(start)
    return Scenario(
        start, -start, np.full(n, 2.0), np.full(n, 2.0), np.full(n, 15.0), np.full(n, 10), BLOCKS, None
    )


def run(make, rng, episodes, steps, overlap_p=0.03, stop_p=0.03):
    errs, feas, gaps, degen, obstacle_rows = [], [], [], [], 0
    for _ in range(episodes):
        sc = make(rng)
        for _ in range(steps):
            e, f, g, d = sc.step(rng, overlap_p, stop_p)
            errs.append(e)
            feas.append(f)
            gaps.append(g)
            degen.append(d)
            obstacle_rows += sum(sc.sim.get_agent_num_obstacle_neighbors(i) > 0 for i in range(sc.n))
    return (
        np.concatenate(errs),
        np.concatenate(feas),
        np.concatenate(gaps),
        np.concatenate(degen),
        obstacle_rows,
    )


def check_small(err, feas, gap, degen):
    ok = ~degen
    e, f, g = err[ok], feas[ok], gap[ok]
    assert np.mean(e > 1e-5) <= 1e-3, f"{np.mean(e > 1e-5):.2e} of agent-steps above 1e-5"
    assert e[f].max() <= 1e-4, f"feasible agent-step off by {e[f].max():.2e}"
    if (~f).any():
        assert g[~f].max() <= 5e-4, f"LP3 objective differs by {g[~f].max():.2e}"
        assert np.mean(e[~f] > 1e-4) <= 0.02
    return e


@pytest.mark.parametrize(("n", "episodes"), [(5, 12), (20, 8)])
def test_circle_crossing_parity(n, episodes):
    rng = np.random.default_rng(100 + n)
    err, feas, gap, degen, _ = run(lambda r: circle_crossing(r, n), rng, episodes, 100)
    e = check_small(err, feas, gap, degen)
    assert len(e) // n >= 800  # states compared (plus the other parametrisation: > 1,000 in total)
    assert (~feas).sum() > 50  # the LP3 branch was exercised


def test_blocks_obstacle_parity():
    rng = np.random.default_rng(7)
    err, feas, gap, degen, obstacle_rows = run(lambda r: blocks(r, 20), rng, 3, 100)
    check_small(err, feas, gap, degen)
    assert obstacle_rows > 0.2 * len(err)  # obstacle lines were actually built


def test_obstacle_tree_matches_rvo2_splits():
    sim = pyrvo.RVOSimulator()
    for poly in SPLIT_POLYGONS:
        sim.add_obstacle([tuple(v) for v in poly])
    sim.process_obstacles()
    m = sim.get_num_obstacle_vertices()
    ours = prepare_obstacles(SPLIT_POLYGONS)
    original = sum(len(p) for p in SPLIT_POLYGONS)
    assert m > original  # the tree split some edges
    assert len(ours.point) == m
    ref = np.array([sim.get_obstacle_vertex(i).to_tuple() for i in range(m)])
    np.testing.assert_allclose(ours.point, ref, atol=1e-6)
    assert list(ours.next) == [sim.get_next_obstacle_vertex(i) for i in range(m)]
    assert list(ours.prev) == [sim.get_prev_obstacle_vertex(i) for i in range(m)]
    assert not ours.convex.all()  # the L-shape has a reflex vertex


def test_random_states_among_split_obstacles():
    """Single steps from random states around convex, non-convex and split obstacles (all obstacle cases).

    Adversarial on purpose: agents are dropped anywhere, often overlapping an obstacle (collision lines
    through the origin) or between nearly antiparallel edges (sliver-shaped feasible sets), where float32
    and float64 LP decisions legitimately differ. The obstacle lines themselves match RVO2's; hence the
    looser shares than for the Blocks scenario, which meets the ≤ 20-agent tolerance.
    """
    rng = np.random.default_rng(3)
    errs, feas_all = [], []
    for _ in range(300):
        n = int(rng.integers(2, 9))
        start = f32(rng.uniform(-6, 6, (n, 2)))
        r_hat = rng.uniform(0.3, 0.5, n) + MARGIN
        sc = Scenario(start, rng.uniform(-6, 6, (n, 2)), r_hat, rng.uniform(0.5, 1.5, n), np.full(n, 8.0),
                      np.full(n, n - 1), SPLIT_POLYGONS)  # fmt: skip
        for i in range(n):
            sc.sim.set_agent_velocity(i, tuple(f32(rng.uniform(-1, 1, 2))))
        e, f, g, d = sc.step(rng, 0.0, 0.05)
        errs.append(e[~d])
        feas_all.append(f[~d])
    e, f = np.concatenate(errs), np.concatenate(feas_all)
    assert len(e) > 1000
    assert (~f).sum() > 100
    assert np.mean(e[f] > 1e-5) <= 5e-3
    assert np.mean(e[~f] > 1e-4) <= 0.03


def test_dense_40_agents_parity_and_neighbour_sets():
    rng = np.random.default_rng(40)
    n = 40
    side = int(np.ceil(np.sqrt(n)))
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n] * 1.1 - side * 0.55
    errs, same = [], []
    for _ in range(4):
        start = grid + rng.uniform(-0.05, 0.05, (n, 2))
        sc = Scenario(start, -start[::-1], np.full(n, 0.46), rng.uniform(0.5, 1.5, n), rng.uniform(5, 10, n),
                      np.full(n, 12))  # fmt: skip
        for _ in range(60):
            pos = sc.positions()
            e, f, g, d = sc.step(rng, 0.0, 0.0)
            errs.append(e[~d])
            d2 = ((pos[:, None, :] - pos[None, :, :]) ** 2).sum(-1)
            for i in range(n):
                order = [
                    j
                    for j in np.argsort(d2[i], kind="stable")
                    if j != i and d2[i, j] < sc.neighbor_dist[i] ** 2
                ]
                ref = {
                    sc.sim.get_agent_agent_neighbor(i, k)
                    for k in range(sc.sim.get_agent_num_agent_neighbors(i))
                }
                same.append(set(order[: sc.max_neighbors[i]]) == ref)
    e = np.concatenate(errs)
    assert np.mean(e > 1e-4) <= 5e-4
    assert np.mean(same) == 1.0


def _crowd_statistics(P, V, r, goal):
    """Per-episode (independent) samples: mean speed, min pair edge distance, mean first-arrival step."""
    E, T, n, _ = P.shape
    speed = np.linalg.norm(V, axis=-1).mean(axis=(1, 2))
    iu = np.triu_indices(n, 1)
    edge = np.linalg.norm(P[:, :, :, None] - P[:, :, None], axis=-1) - (
        r[:, None, :, None] + r[:, None, None, :]
    )
    min_distance = edge[:, :, iu[0], iu[1]].min(axis=(1, 2))
    arrived = np.linalg.norm(P - goal[:, None], axis=-1) < r[:, None]
    arrival = np.where(arrived.any(1), arrived.argmax(1), T).mean(1)
    return speed, min_distance, arrival


def test_crowd_statistics_match_pyrvo():
    """Whole crowds simulated by RVO2 and by our kernel (independent circle-crossing draws, 20 agents,
    100 steps) have the same distributions of per-episode mean speed, minimum edge distance and mean
    goal-arrival time (two-sample KS, p > 0.01 each)."""
    E, n, T = 60, 20, 100

    def draw(seed):
        rng = np.random.default_rng(seed)
        theta = rng.uniform(0, 2 * np.pi, (E, n))
        start = 6 * np.sqrt(2) * np.stack([np.cos(theta), np.sin(theta)], -1) + rng.uniform(-1, 1, (E, n, 2))
        return start, rng.uniform(0.3, 0.5, (E, n)), rng.uniform(0.5, 1.5, (E, n)), rng.uniform(5, 10, (E, n))

    def prefs(p, goal, r):
        d = goal - p
        dist = np.linalg.norm(d, axis=-1, keepdims=True)
        return np.where(dist < r[..., None], 0.0, d / np.maximum(dist, 1e-12) * np.minimum(dist, 1.0))

    start, r, vp, nd = draw(1)
    P1, V1 = np.zeros((E, T, n, 2)), np.zeros((E, T, n, 2))
    for e in range(E):
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(DT)
        for i in range(n):
            sim.add_agent(tuple(start[e, i]), float(nd[e, i]), n - 1, TAU, TAU, float(r[e, i] + MARGIN),
                          float(vp[e, i]), (0.0, 0.0))  # fmt: skip
        for t in range(T):
            p = np.array([sim.get_agent_position(i).to_tuple() for i in range(n)])
            for i, u in enumerate(prefs(p, -start[e], r[e])):
                sim.set_agent_pref_velocity(i, (float(u[0]), float(u[1])))
            sim.do_step()
            P1[e, t] = [sim.get_agent_position(i).to_tuple() for i in range(n)]
            V1[e, t] = [sim.get_agent_velocity(i).to_tuple() for i in range(n)]
    ref = _crowd_statistics(P1, V1, r, -start)

    start, r, vp, nd = draw(2)
    P2, V2 = np.zeros((E, T, n, 2)), np.zeros((E, T, n, 2))
    p, v, one = start.copy(), np.zeros((E, n, 2)), np.ones((E, n), dtype=bool)
    for t in range(T):
        v = orca_step(p, v, r, prefs(p, -start, r), vp, nd, np.full((E, n), n - 1), one, one, one,
                      np.full((E, n), -1), dt=DT)  # fmt: skip
        p = p + DT * v
        P2[:, t], V2[:, t] = p, v
    ours = _crowd_statistics(P2, V2, r, -start)
    for name, a, b in zip(("speed", "min distance", "arrival"), ref, ours):
        pvalue = stats.ks_2samp(a, b).pvalue
        print(f"{name}: KS p = {pvalue:.3f}")
        assert pvalue > 0.01, name
