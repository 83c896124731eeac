"""Crowd viewer: frame shape/dtype, what is drawn where, edge cases, GIF export, lazy human window."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from crowdgrid.agents.protocols import WorldView
from crowdgrid.envs.viewer import (
    GOAL,
    HUMAN_HIDDEN,
    HUMAN_VISIBLE,
    ROBOT,
    HumanWindow,
    TrailBuffer,
    export_episode,
    render_frame,
)


def _view(**overrides) -> WorldView:
    base = dict(
        robot_position=np.array([0.0, 0.0]),
        robot_velocity=np.array([0.0, 0.0]),
        robot_radius=0.3,
        robot_goal=np.array([5.0, 5.0]),
        robot_v_pref=1.0,
        human_position=np.array([[-5.0, 0.0], [0.0, -5.0]]),
        human_velocity=np.zeros((2, 2)),
        human_radius=np.array([0.4, 0.4]),
        human_visible=np.array([True, False]),
        dt=0.25,
    )
    base.update(overrides)
    return WorldView(**base)


def _px(world_xy, size=400, extent=10.0):
    scale = size / (2 * extent)
    return int(size / 2 - world_xy[1] * scale), int(world_xy[0] * scale + size / 2)


def test_frame_shape_dtype_and_colours_at_known_places():
    frame = render_frame(_view(), sensor_range=5.0, size=400)
    assert frame.shape == (400, 400, 3) and frame.dtype == np.uint8
    assert tuple(frame[_px((0.0, 0.0))]) == ROBOT
    assert tuple(frame[_px((-5.0, 0.0))]) == HUMAN_VISIBLE
    assert tuple(frame[_px((0.0, -5.0))]) == HUMAN_HIDDEN
    assert tuple(frame[_px((5.0, 5.0))]) == GOAL
    rect = render_frame(_view(), size=(120, 200))
    assert rect.shape == (120, 200, 3)


def test_trails_are_drawn_and_bounded():
    buf = TrailBuffer(length=3)
    for x in np.linspace(-8.0, -2.0, 6):
        buf.push(_view(robot_position=np.array([x, 8.0])))
    robot, humans = buf.arrays()
    assert robot.shape == (3, 2) and humans.shape == (3, 2, 2)
    np.testing.assert_allclose(robot[:, 0], [-4.4, -3.2, -2.0])
    plain = render_frame(_view(), grid=False)
    trailed = render_frame(_view(), trails=buf, grid=False)
    r, c = _px((-3.2, 8.0))
    assert tuple(plain[r, c]) == (255, 255, 255) and tuple(trailed[r, c]) != (255, 255, 255)
    buf.clear()
    assert buf.arrays()[0].shape == (0, 2)


def test_edge_cases_do_not_crash():
    no_humans = _view(
        human_position=np.zeros((0, 2)),
        human_velocity=np.zeros((0, 2)),
        human_radius=np.zeros(0),
        human_visible=np.zeros(0, bool),
    )
    assert render_frame(no_humans).shape == (400, 400, 3)
    nan_human = _view(human_position=np.array([[np.nan, 0.0], [100.0, 100.0]]))  # NaN and off-screen
    assert render_frame(nan_human, sensor_range=np.inf).dtype == np.uint8
    with pytest.raises(ValueError, match="size"):
        render_frame(_view(), size=2)


def test_gif_export_round_trip(tmp_path):
    pytest.importorskip("imageio")
    import imageio.v3 as iio

    frames = [render_frame(_view(robot_position=np.array([x, 0.0])), size=64) for x in (0.0, 1.0, 2.0)]
    out = export_episode(frames, tmp_path / "ep.gif", fps=5)
    back = iio.imread(out, index=None)
    assert back.shape[0] == 3 and back.shape[1:3] == (64, 64)
    with pytest.raises(ValueError, match="frames"):
        export_episode([], tmp_path / "x.gif")
    with pytest.raises(ValueError, match="path"):
        export_episode(frames, tmp_path / "x.avi")
    with pytest.raises(ValueError, match=r"frames\[1\]"):
        export_episode([frames[0], frames[1][:10]], tmp_path / "x.gif")


@pytest.mark.skipif(
    any(importlib.util.find_spec(m) for m in ("imageio_ffmpeg", "av")), reason="an ffmpeg plugin is installed"
)
def test_mp4_without_plugin_is_a_clear_error(tmp_path):
    frames = [render_frame(_view(), size=32)]
    with pytest.raises(RuntimeError, match="imageio-ffmpeg"):
        export_episode(frames, tmp_path / "ep.mp4")


def test_human_window_is_lazy():
    window = HumanWindow()
    assert not window.is_open
    window.close()  # closing an unopened window is a no-op
    assert not window.is_open


def test_human_window_shows_frames_headless():
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    window = HumanWindow(fps=1000.0)
    frame = render_frame(_view(), size=48)
    window.show(frame)
    assert window.is_open
    window.show(render_frame(_view(robot_position=np.array([1.0, 1.0])), size=48))  # reuses the window
    np.testing.assert_array_equal(
        window._image.get_array(), render_frame(_view(robot_position=np.array([1.0, 1.0])), size=48)
    )
    window.close()
    assert not window.is_open
