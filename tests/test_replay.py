"""Replay HTML (`slopebal run ... --html`): Meshcat recording as one offline static file.

A short run of the robot holding its posture on a pitching board is recorded once per module;
the tests check the file needs no network, that headless Chromium draws the robot (two replay
times give different pictures), and that the recorder is only in a diagram when asked for.
"""

import re

import numpy as np
import pytest
from matplotlib.image import imread
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from slopebal_drake.replay import (
    INSTALL_HINT,
    add_replay_recorder,
    chromium_path,
    has_replay_recorder,
    screenshot_html,
)
from slopebal_drake.robot.board import BoardProfile
from slopebal_drake.robot.plant import PlantConfig, add_posture_hold, build_robot_on_board

DURATION = 1.5  # [s] simulated and recorded
# Board pitch (0.15 rad, 1 s period, 1 s ramp-in): about -0.07 rad at 0.75 s, +0.15 rad at 1.25 s.
TIMES = (0.75, 1.25)
WINDOW = (800, 600)
# Robot-only colours of the URDF's visuals: feet (0.2, 0.4, 0.8) and hands (0.9, 0.5, 0.1).
MIN_ROBOT_PIXELS = 100

needs_chromium = pytest.mark.skipif(chromium_path() is None, reason=INSTALL_HINT)


def _robot_on_pitching_board(builder):
    config = PlantConfig(board_profile=BoardProfile.sinusoid("pitch", 0.15, 1.0))
    handles = build_robot_on_board(builder, config)
    add_posture_hold(builder, handles)
    return handles


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """(html path, diagram) of a DURATION-second recorded run."""
    builder = DiagramBuilder()
    handles = _robot_on_pitching_board(builder)
    recorder = add_replay_recorder(builder, handles.scene_graph)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    recorder.start(simulator)
    simulator.AdvanceTo(DURATION)
    path = recorder.write_html(tmp_path_factory.mktemp("replay") / "out" / "replay.html")
    return path, diagram


def test_html_is_self_contained(recording):
    path, _ = recording
    html = path.read_text(encoding="utf-8")
    assert len(html) > 1_000_000  # the viewer's JavaScript is inline
    assert "MeshCat.Viewer" in html
    scripts = re.findall(r"<script\b[^>]*>", html, flags=re.IGNORECASE)
    assert scripts, "no <script> at all"
    external = [s for s in scripts if re.search(r"\bsrc\s*=", s, flags=re.IGNORECASE)]
    assert not external, f"script tags with a src: {external}"
    assert not re.search(r"<script\b[^>]*\bsrc\s*=\s*[\"']?(https?:)?//", html, re.IGNORECASE)
    assert not re.search(r"<link\b[^>]*\bhref\s*=\s*[\"']?(https?:)?//", html, re.IGNORECASE)
    # Every scene command is fetched from a data: URL, none from a server.
    fetched = re.findall(r"fetch\(\s*[\"']([a-z]+):", html)
    assert fetched and set(fetched) == {"data"}
    assert not list(path.parent.glob(".replay.html.*")), "temporary file left behind"


def _robot_pixels(rgb: np.ndarray) -> tuple[int, int]:
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    blue = (b > 0.6) & (r < 0.3) & (g < 0.6)
    orange = (r > 0.7) & (g > 0.3) & (g < 0.7) & (b < 0.3)
    return int(blue.sum()), int(orange.sum())


@needs_chromium
def test_chromium_draws_the_robot_at_two_replay_times(recording, tmp_path):
    path, _ = recording
    images = []
    for t in TIMES:
        shot = screenshot_html(path, tmp_path / f"replay_{t:.2f}.png", replay_time=t,
                               window=WINDOW, timeout=60)
        # Real-time playback: the clip lasts the simulated time; the page shows the time asked.
        assert shot.duration == pytest.approx(DURATION, abs=0.05)
        assert shot.time == pytest.approx(t, abs=1e-6)
        rgb = imread(shot.path)[..., :3].astype(float)
        assert rgb.shape == (WINDOW[1], WINDOW[0], 3)
        # Not blank: not one colour, real contrast.
        assert rgb.std() > 0.05
        assert len(np.unique((rgb * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 200
        feet, hands = _robot_pixels(rgb)
        assert feet > MIN_ROBOT_PIXELS and hands > MIN_ROBOT_PIXELS, (feet, hands)
        images.append(rgb)
    changed = np.abs(images[0] - images[1]).max(axis=-1) > 0.1
    assert changed.mean() > 0.005, f"only {changed.sum()} pixels differ between {TIMES} s"


def test_recorder_only_when_asked(recording):
    _, with_recorder = recording
    assert has_replay_recorder(with_recorder)
    builder = DiagramBuilder()
    _robot_on_pitching_board(builder)
    assert not has_replay_recorder(builder.Build())


def test_experiment_diagram_has_no_visualizer_by_default():
    from slopebal_drake.diagram import build_diagram
    from slopebal_drake.scenario import load_scenario

    loop = build_diagram(load_scenario("flat_balance"))
    assert not has_replay_recorder(loop.diagram)


def test_write_html_needs_start(tmp_path):
    builder = DiagramBuilder()
    handles = _robot_on_pitching_board(builder)
    recorder = add_replay_recorder(builder, handles.scene_graph)
    builder.Build()
    with pytest.raises(RuntimeError, match="start"):
        recorder.write_html(tmp_path / "replay.html")
    assert not (tmp_path / "replay.html").exists()
