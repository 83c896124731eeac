"""The seed's behaviour tree for collaborative transport, in ``py_trees`` (the ``bt`` extra).

Seed (CONCERT, "Applying grid world based reinforcement learning to real world collaborative transport"):
a sequence of the learned *Connect* node (move next to the object and connect; any policy) and the
scripted *MoveCompound* node (the human guides the human-object-robot compound to the goal). Here both
nodes drive one single-agent env with ``task="transport"``
(:class:`~crowdgrid.gridworld.single_agent.ConstructionSiteEnv`): Connect ticks the policy until the
robot is connected, MoveCompound holds (action 4) while the core moves the compound, until the object is
on the goal. A truncated episode makes the running node fail.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

from crowdgrid.gridworld.state import PHASE, ROBOT_CONNECTED, SUCCESS

__all__ = ["Policy", "TransportContext", "build_transport_tree", "run_transport_episode"]


def _py_trees():
    try:
        import py_trees
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError('the behaviour tree needs py_trees: pip install "crowdgrid[bt]"') from exc
    return py_trees


class Policy(Protocol):
    def act(self, observation: dict) -> int: ...


@dataclass
class TransportContext:
    """What the nodes share: the env, its last observation / info, and the episode flags."""

    env: Any  # ConstructionSiteEnv with task="transport"
    observation: dict
    info: dict
    terminated: bool = False
    truncated: bool = False
    log: list[str] = field(default_factory=list)  # node name per env step

    def step(self, action: int, node: str) -> None:
        self.observation, _, self.terminated, self.truncated, self.info = self.env.step(action)
        self.log.append(node)

    @property
    def row(self):
        return self.env.grid_state.ints[0]


def build_transport_tree(context: TransportContext, connect_policy: Policy):
    """``Sequence(Connect(policy), MoveCompound)`` over ``context`` (a ``py_trees`` behaviour)."""
    py_trees = _py_trees()
    Status = py_trees.common.Status

    class Connect(py_trees.behaviour.Behaviour):
        """Learned node: act with ``connect_policy`` until the robot is connected."""

        def update(self):
            if context.row[ROBOT_CONNECTED]:
                return Status.SUCCESS
            if context.truncated or context.terminated:
                return Status.FAILURE
            context.step(int(connect_policy.act(context.observation)), "Connect")
            if context.row[ROBOT_CONNECTED]:
                return Status.SUCCESS
            return Status.FAILURE if context.truncated else Status.RUNNING

    class MoveCompound(py_trees.behaviour.Behaviour):
        """Scripted node: hold while the human guides the compound to the goal."""

        def update(self):
            if context.row[SUCCESS]:
                return Status.SUCCESS
            if context.truncated or context.terminated:
                return Status.FAILURE
            context.step(4, "MoveCompound" if context.row[PHASE] else "WaitForHuman")
            if context.row[SUCCESS]:
                return Status.SUCCESS
            return Status.FAILURE if context.truncated else Status.RUNNING

    return py_trees.composites.Sequence(
        name="CollaborativeTransport",
        memory=True,
        children=[Connect(name="Connect"), MoveCompound(name="MoveCompound")],
    )


def run_transport_episode(env: Any, connect_policy: Policy, seed: int | None = None, max_ticks: int = 1000):
    """Reset ``env``, tick the tree until it succeeds or fails; returns ``(status_name, context)``."""
    py_trees = _py_trees()
    observation, info = env.reset(seed=seed)
    context = TransportContext(env=env, observation=observation, info=info)
    tree = build_transport_tree(context, connect_policy)
    tree.setup_with_descendants()
    for _ in range(max_ticks):
        tree.tick_once()
        if tree.status in (py_trees.common.Status.SUCCESS, py_trees.common.Status.FAILURE):
            break
    return tree.status.name, context
