"""Reference options of the scripted robots (issue 3): perception modes, memory, frozen radii, M = all.

Every test uses a hand-built :class:`WorldView` whose answer follows from the option's definition in
:mod:`crowdgrid.agents.planners` (CrowdNav++'s ``last_human_states`` and ``ORCA.predict``).
"""

from __future__ import annotations

import numpy as np
import pytest

from crowdgrid.agents.planners import (
    PERCEPTIONS,
    PLACEHOLDER_POSITION,
    PLACEHOLDER_RADIUS,
    REFERENCE_OPTIONS,
    HumanMemory,
    ORCARobot,
    SocialForceRobot,
    make_planner,
)
from crowdgrid.agents.protocols import WorldView


def view(positions, velocities, radii, visible, *, robot=(0.0, 0.0), goal=(6.0, 0.0), velocity=(0.0, 0.0)):
    return WorldView(
        robot_position=np.array(robot, dtype=float),
        robot_velocity=np.array(velocity, dtype=float),
        robot_radius=0.3,
        robot_goal=np.array(goal, dtype=float),
        robot_v_pref=1.0,
        human_position=np.array(positions, dtype=float).reshape(-1, 2),
        human_velocity=np.array(velocities, dtype=float).reshape(-1, 2),
        human_radius=np.array(radii, dtype=float).reshape(-1),
        human_visible=np.array(visible, dtype=bool).reshape(-1),
        dt=0.25,
    )


def test_memory_placeholder_then_live_then_extrapolated():
    memory = HumanMemory()
    # step 0 (reset branch): human 0 visible, human 1 never seen -> placeholder
    w0 = view([[1.0, 0.0], [9.0, 9.0]], [[0.4, 0.0], [1.0, 1.0]], [0.4, 0.45], [True, False])
    p, v, r = memory.update(w0)
    np.testing.assert_array_equal(p, [[1.0, 0.0], PLACEHOLDER_POSITION])
    np.testing.assert_array_equal(v, [[0.4, 0.0], [0.0, 0.0]])
    np.testing.assert_array_equal(r, [0.4, PLACEHOLDER_RADIUS])
    # steps 1, 2: human 0 leaves the sensor range -> last seen state moved at its last velocity, each step
    w1 = w0._replace(
        human_position=np.array([[7.0, 7.0], [9.0, 9.0]]), human_visible=np.array([False, False])
    )
    p, v, r = memory.update(w1)
    np.testing.assert_allclose(p[0], [1.0 + 0.4 * 0.25, 0.0])
    p, v, r = memory.update(w1)
    np.testing.assert_allclose(p[0], [1.0 + 2 * 0.4 * 0.25, 0.0])
    np.testing.assert_array_equal(p[1], PLACEHOLDER_POSITION)  # placeholder has v = 0: stays
    assert r[0] == 0.4
    # human 1 becomes visible: its true state replaces the placeholder
    w3 = w1._replace(human_visible=np.array([False, True]))
    p, v, r = memory.update(w3)
    np.testing.assert_array_equal(p[1], [9.0, 9.0])
    np.testing.assert_array_equal(v[1], [1.0, 1.0])
    assert r[1] == 0.45
    # reset: back to the reset branch
    memory.reset()
    p, _, _ = memory.update(w1)
    np.testing.assert_array_equal(p, [PLACEHOLDER_POSITION, PLACEHOLDER_POSITION])


def test_memory_outputs_are_copies_and_shape_checked():
    memory = HumanMemory()
    w = view([[1.0, 0.0]], [[0.0, 0.0]], [0.3], [True])
    p, _, _ = memory.update(w)
    p[:] = 99.0
    p2, _, _ = memory.update(w)
    np.testing.assert_array_equal(p2, [[1.0, 0.0]])
    with pytest.raises(ValueError, match="human_visible"):
        memory.update(w._replace(human_visible=np.array([True, False])))


@pytest.mark.parametrize("cls", [ORCARobot, SocialForceRobot])
def test_unknown_perception_raises(cls):
    with pytest.raises(ValueError, match="perception"):
        cls(perception="telepathy")
    assert set(PERCEPTIONS) == {"visible", "memory", "all"}


def _blocking_scene():
    """A human right in front of the robot (on the robot-goal line), outside the sensor range flag."""
    return view([[1.2, 0.0], [-5.0, 5.0]], [[0.0, 0.0], [0.0, 0.0]], [0.4, 0.3], [False, False])


@pytest.mark.parametrize("cls", [ORCARobot, SocialForceRobot])
def test_perception_all_reacts_to_invisible_humans_visible_does_not(cls):
    w = _blocking_scene()
    free = cls(perception="visible").act({}, w)
    # nobody perceived: straight to the goal (ORCA at v_pref; SF from rest gains dt·KI·v_pref = 0.25 m/s)
    np.testing.assert_allclose(free, [1.0 if cls is ORCARobot else 0.25, 0.0], atol=1e-9)
    seen = cls(perception="all").act({}, w)
    assert not np.allclose(seen, free, atol=1e-3)
    # 'all' equals 'visible' on the same scene with every flag set
    np.testing.assert_allclose(
        seen, cls(perception="visible").act({}, w._replace(human_visible=np.ones(2, bool))), atol=1e-12
    )


@pytest.mark.parametrize("cls", [ORCARobot, SocialForceRobot])
def test_memory_perception_keeps_avoiding_a_human_that_left_the_sensor_range(cls):
    planner = cls(perception="memory")
    planner.reset(seed=0)
    seen = view([[1.2, 0.0]], [[0.0, 0.0]], [0.4], [True])
    first = planner.act({}, seen)
    # the human is now invisible (and in truth far away); memory keeps it where it was (v = 0)
    gone = seen._replace(human_position=np.array([[-8.0, -8.0]]), human_visible=np.array([False]))
    remembered = planner.act({}, gone)
    reference = cls(perception="visible").act({}, seen)
    np.testing.assert_allclose(first, reference, atol=1e-12)
    np.testing.assert_allclose(remembered, reference, atol=1e-12)
    # after reset the unseen human is the far placeholder: the command is (almost) straight to the goal
    planner.reset(seed=1)
    fresh = planner.act({}, gone)
    alone = cls().act(
        {},
        gone._replace(
            human_position=np.zeros((0, 2)),
            human_velocity=np.zeros((0, 2)),
            human_radius=np.zeros(0),
            human_visible=np.zeros(0, bool),
        ),
    )
    np.testing.assert_allclose(fresh, alone, atol=1e-3)


def test_orca_frozen_radii_keep_the_first_call_radii_across_resets():
    # first call: the human has radius 0.3; later the same slot holds a 0.5 m human
    small = view([[2.0, 0.05]], [[0.0, 0.0]], [0.3], [True])
    big = small._replace(human_radius=np.array([0.5]))
    frozen = ORCARobot(frozen_radii=True)
    frozen.act({}, small)
    frozen.reset(seed=1)  # a new episode does not rebuild the "simulator"
    np.testing.assert_allclose(frozen.act({}, big), ORCARobot().act({}, small), atol=1e-12)
    assert not np.allclose(ORCARobot().act({}, big), ORCARobot().act({}, small), atol=1e-4)
    # a different number of perceived agents rebuilds it with the current radii
    two = view([[2.0, 0.05], [-3.0, 3.0]], [[0.0, 0.0], [0.0, 0.0]], [0.5, 0.3], [True, True])
    np.testing.assert_allclose(frozen.act({}, two), ORCARobot().act({}, two), atol=1e-12)


def test_orca_max_neighbors_none_uses_every_perceived_human():
    rng = np.random.default_rng(4)
    n = 14
    pos = rng.uniform(0.8, 3.0, (n, 2)) * rng.choice([-1.0, 1.0], (n, 2))
    w = view(pos, rng.uniform(-1, 1, (n, 2)), rng.uniform(0.3, 0.5, n), np.ones(n, bool))
    np.testing.assert_allclose(
        ORCARobot(max_neighbors=None).act({}, w), ORCARobot(max_neighbors=n).act({}, w), atol=1e-12
    )
    with pytest.raises(ValueError, match="max_neighbors"):
        ORCARobot(max_neighbors=-1)


def test_orca_without_human_velocities_ignores_a_crossing_human():
    # a human about to cross the robot's path from below; as a static point it is no obstacle ahead
    w = view([[2.0, -2.0]], [[0.0, 1.0]], [0.3], [True])
    moving = ORCARobot().act({}, w)
    static = ORCARobot(human_velocities=False).act({}, w)
    np.testing.assert_allclose(static, ORCARobot().act({}, w._replace(human_velocity=np.zeros((1, 2)))))
    assert not np.allclose(moving, static, atol=1e-3)


def test_reference_options_build_and_stay_bounded():
    rng = np.random.default_rng(7)
    for name, options in REFERENCE_OPTIONS.items():
        planner = make_planner(name, **options)
        planner.reset(seed=0)
        for _ in range(50):
            n = 6
            w = view(
                rng.uniform(-3, 3, (n, 2)), rng.uniform(-1, 1, (n, 2)), rng.uniform(0.3, 0.5, n),
                rng.random(n) < 0.5, velocity=rng.uniform(-0.7, 0.7, 2),
            )  # fmt: skip
            a = planner.act({}, w)
            assert np.all(np.isfinite(a)) and np.linalg.norm(a) <= 1.0 + 1e-12
