"""Offline replay of a run: Drake's Meshcat recording, published as one static HTML file.

:func:`add_replay_recorder` adds a ``MeshcatVisualizer`` (illustration geometry: robot, board,
pendulum, bottle) to a ``DiagramBuilder`` before ``Build``; it is only added when a replay is
asked for, so a run without one pays nothing. Around the simulation::

    recorder = add_replay_recorder(builder, handles.scene_graph)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    recorder.start(simulator)          # before or after simulator.Initialize()
    simulator.AdvanceTo(T)
    recorder.write_html(out / "replay.html")

The file is ``Meshcat.StaticHtml()``: the viewer's JavaScript and every geometry/animation
command inline, so it needs no server and no network (the only URLs in it are help links and
a VR-controller profile path that only WebXR uses). Opened in a browser it plays the recording
once at real time (one animation frame per publish, ``1 / publish_period`` frames per second);
"Open Controls" > Animations has play, pause, reset and the time scrubber.

:func:`screenshot_html` renders such a file in headless Chromium (WebGL on the SwiftShader
software renderer), waits until the scene and its recording are loaded, optionally pauses the
animation at a chosen replay time, and writes a PNG. It drives the browser over the DevTools
protocol on a pipe (``--remote-debugging-pipe``), so it needs nothing beyond the browser.
"""

from __future__ import annotations

import base64
import json
import logging
import math
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.geometry import (
    Meshcat,
    MeshcatParams,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    Role,
)

DEFAULT_PUBLISH_PERIOD = 1.0 / 30.0  # [s], one recorded frame per publish
# Default view: in front of the robot and to its right, looking at the middle of the robot,
# so that both the board's pitch and its roll show. Drake's z-up world frame [m].
DEFAULT_CAMERA = (1.1, -1.35, 0.8)
DEFAULT_TARGET = (0.0, 0.0, 0.35)

INSTALL_HINT = "install Debian's chromium (apt-get install chromium) to run this test"
CHROMIUM_ENV = "SLOPEBAL_CHROMIUM"  # optional path of the browser executable

# Headless, offline, software WebGL; no sandbox (CI runs as root); nothing phones home.
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-extensions",
    "--disable-dev-shm-usage",
    "--hide-scrollbars",
    "--mute-audio",
)


class ReplayRecorder:
    """A MeshcatVisualizer in a diagram, recording for :meth:`write_html`.

    Made by :func:`add_replay_recorder`. Attributes ``meshcat`` and ``visualizer`` are the
    Drake objects; ``publish_period`` is the recording's frame period [s].
    """

    def __init__(self, meshcat: Meshcat, visualizer: MeshcatVisualizer, publish_period: float):
        self.meshcat = meshcat
        self.visualizer = visualizer
        self.publish_period = float(publish_period)
        self._recording = False
        self._started = False

    @property
    def recording(self) -> bool:
        """True between :meth:`start` and :meth:`stop`."""
        return self._recording

    def start(self, root) -> None:
        """Start recording, and record the current frame.

        Args:
            root: the ``Simulator`` that will run the diagram, or the diagram's root
                ``Context``. Call before advancing it (before or after ``Initialize``).
        """
        context = root.get_mutable_context() if hasattr(root, "get_mutable_context") else root
        self.visualizer.StartRecording(set_transforms_while_recording=False)
        self._recording = True
        self._started = True
        self.visualizer.ForcedPublish(self.visualizer.GetMyContextFromRoot(context))

    def stop(self) -> None:
        """Stop recording and publish the recording to the Meshcat scene (idempotent)."""
        if not self._started:
            raise RuntimeError("ReplayRecorder.start() was not called before the simulation")
        if self._recording:
            self.visualizer.StopRecording()
            self._recording = False
        self.visualizer.PublishRecording()

    def html(self) -> str:
        """Stop (if recording) and return ``Meshcat.StaticHtml()`` of the recorded scene."""
        self.stop()
        return self.meshcat.StaticHtml()

    def write_html(self, path) -> Path:
        """Stop, publish the recording and write the static HTML to ``path`` atomically.

        The parent folder is created. Returns the path written.
        """
        path = Path(path)
        text = self.html()
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
            os.chmod(tmp, 0o644)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        return path


def add_replay_recorder(
    builder,
    scene_graph,
    *,
    publish_period: float = DEFAULT_PUBLISH_PERIOD,
    camera=DEFAULT_CAMERA,
    target=DEFAULT_TARGET,
) -> ReplayRecorder:
    """Add a recording MeshcatVisualizer of ``scene_graph``'s illustration geometry.

    Call before ``builder.Build()``. The Meshcat instance listens only on localhost, on an
    ephemeral port (nothing needs to connect to it: the result is the static file).

    Args:
        builder: the DiagramBuilder holding ``scene_graph``.
        scene_graph: the SceneGraph to draw.
        publish_period: frame period of the recording [s].
        camera: initial camera position in the world [m] (None keeps Meshcat's default view).
        target: point the initial camera looks at [m].

    Returns:
        the :class:`ReplayRecorder`; call its :meth:`~ReplayRecorder.start` before the
        simulation and :meth:`~ReplayRecorder.write_html` after it.
    """
    if not (publish_period > 0.0 and math.isfinite(publish_period)):
        raise ValueError(f"publish_period must be > 0, got {publish_period}")
    # Meshcat always starts its local server and logs its address at INFO; the replay is only
    # ever written to a file, so that line would be noise (one per run in `reproduce`).
    drake_logger = logging.getLogger("drake")
    level = drake_logger.level
    drake_logger.setLevel(max(level, logging.WARNING))
    try:
        meshcat = Meshcat(MeshcatParams(host="localhost", port=0, show_stats_plot=False))
    finally:
        drake_logger.setLevel(level)
    if camera is not None:
        meshcat.SetCameraPose(np.asarray(camera, float), np.asarray(target, float))
    params = MeshcatVisualizerParams(role=Role.kIllustration, publish_period=publish_period)
    visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
    visualizer.set_name("replay_visualizer")
    return ReplayRecorder(meshcat, visualizer, publish_period)


def has_replay_recorder(diagram) -> bool:
    """True if ``diagram`` (recursively) contains a MeshcatVisualizer."""
    for system in diagram.GetSystems():
        if isinstance(system, MeshcatVisualizer):
            return True
        if hasattr(system, "GetSystems") and has_replay_recorder(system):
            return True
    return False


# ------------------------------------------------------------------------------------------
# Headless Chromium


def chromium_path() -> str | None:
    """The Chromium executable (``$SLOPEBAL_CHROMIUM`` or ``chromium`` on PATH), or None."""
    override = os.environ.get(CHROMIUM_ENV)
    if override:
        return override if os.access(override, os.X_OK) else None
    return shutil.which("chromium")


@dataclass(frozen=True)
class Screenshot:
    """What :func:`screenshot_html` saw.

    Attributes:
        path: the PNG written.
        duration: length of the page's recording [s] (0 if it has none).
        time: replay time shown [s] (the animation's time when the picture was taken).
        size: (width, height) [px].
    """

    path: Path
    duration: float
    time: float
    size: tuple[int, int]


# Runs in the page: wait for the viewer and the recording, optionally pause at a replay time,
# let two frames render, report what is shown.
_WAIT_AND_SEEK_JS = """
(async (T, timeoutMs) => {
  const t0 = performance.now();
  const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
  const frame = () => new Promise((r) => requestAnimationFrame(() => r()));
  const loaded = () => window.viewer && viewer.animator && viewer.animator.actions.length > 0;
  while (!loaded()) {
    if (performance.now() - t0 > timeoutMs) {
      const waited = ((performance.now() - t0) / 1000).toFixed(1);
      return {ok: false, why: (window.viewer ? "no Meshcat recording (animation) loaded"
                                             : "no Meshcat viewer") + " after " + waited + " s"};
    }
    await sleep(50);
  }
  const a = viewer.animator;
  if (T !== null) {
    a.pause();
    a.seek(T);
    a.display_progress(T);
  }
  viewer.set_dirty();
  await frame();
  await frame();
  const shown = a.actions.reduce((m, x) => Math.max(m, x.time), 0);
  return {ok: true, duration: a.duration, time: shown};
})(%s, %s)
"""

# fds 3 and 4 are Chromium's DevTools pipe (read, write); the parent's ends are passed here
# under other numbers and moved into place just before exec (no preexec_fn in a threaded
# process: Meshcat's server runs threads).
_TRAMPOLINE = (
    "import fcntl, os, sys\n"
    "a, b = int(sys.argv[1]), int(sys.argv[2])\n"
    "r, w = fcntl.fcntl(a, fcntl.F_DUPFD, 10), fcntl.fcntl(b, fcntl.F_DUPFD, 10)\n"
    "os.close(a); os.close(b); os.dup2(r, 3); os.dup2(w, 4); os.close(r); os.close(w)\n"
    "os.execv(sys.argv[3], sys.argv[3:])\n"
)


class _DevToolsPipe:
    """Minimal DevTools-protocol client over Chromium's ``--remote-debugging-pipe``."""

    def __init__(self, proc, read_fd: int, write_fd: int):
        self._proc = proc
        self._rfd = read_fd
        self._wfd = write_fd
        self._buf = b""
        self._next_id = 0
        self.events: list[dict] = []

    def _read_message(self, deadline: float) -> dict:
        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("headless Chromium did not answer in time")
            ready, _, _ = select.select([self._rfd], [], [], min(left, 0.5))
            if not ready:
                if _exited(self._proc):
                    raise RuntimeError("Chromium exited early")
                continue
            chunk = os.read(self._rfd, 1 << 20)
            if not chunk:
                raise RuntimeError("Chromium closed the DevTools pipe")
            self._buf += chunk
        raw, self._buf = self._buf.split(b"\0", 1)
        return json.loads(raw)

    def call(self, method: str, params: dict | None = None, *, session: str | None = None,
             deadline: float) -> dict:
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params or {}}
        if session is not None:
            message["sessionId"] = session
        data = json.dumps(message).encode() + b"\0"
        while data:
            data = data[os.write(self._wfd, data):]
        while True:
            reply = self._read_message(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"DevTools {method}: {reply['error']}")
                return reply.get("result", {})
            self.events.append(reply)

    def wait_event(self, method: str, *, session: str | None, deadline: float) -> dict:
        for i, ev in enumerate(self.events):
            if ev.get("method") == method and ev.get("sessionId") == session:
                return self.events.pop(i)
        while True:
            ev = self._read_message(deadline)
            if ev.get("method") == method and ev.get("sessionId") == session:
                return ev
            self.events.append(ev)


def _exited(proc) -> bool:
    """True once the process has exited, without reaping it (its pid stays reserved)."""
    if proc.returncode is not None:
        return True
    flags = os.WEXITED | os.WNOHANG | os.WNOWAIT
    return os.waitid(os.P_PID, proc.pid, flags) is not None


def _stop(proc) -> None:
    """End the browser we started: it and its helpers form its own process group."""
    deadline = time.monotonic() + 5.0
    while not _exited(proc) and time.monotonic() < deadline:
        time.sleep(0.05)  # after Browser.close it exits by itself
    if proc.returncode is None:  # not reaped yet, so the group id is still ours
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # what is left of that group (helpers)
        except ProcessLookupError:
            pass
    proc.wait()


def screenshot_html(
    html_path,
    png_path,
    *,
    replay_time: float | None = None,
    window: tuple[int, int] = (800, 600),
    timeout: float = 60.0,
) -> Screenshot:
    """Render a Meshcat static HTML file in headless Chromium and save a PNG screenshot.

    The page is opened from a ``file://`` URL with a fresh profile and no network use. The
    call waits until the viewer exists and the recording (``set_animation``, the file's last
    command) is loaded, then, if ``replay_time`` is given, pauses the animation and seeks it
    to that time (clamped to ``[0, duration]``); with ``replay_time=None`` the recording keeps
    playing from the start and the picture is taken as soon as it is loaded (about t = 0).

    Args:
        html_path: the HTML file (``Meshcat.StaticHtml()`` output).
        png_path: the PNG to write (parent folder created).
        replay_time: replay time to show [s], or None.
        window: viewport (width, height) [px].
        timeout: overall limit [s].

    Returns:
        :class:`Screenshot`.

    Raises:
        FileNotFoundError: Chromium is not installed (see :data:`INSTALL_HINT`) or no html.
        TimeoutError: the scene did not load within ``timeout``.
        RuntimeError: the page has no Meshcat recording, or the browser failed.
    """
    exe = chromium_path()
    if exe is None:
        raise FileNotFoundError(f"no Chromium executable: {INSTALL_HINT}")
    html_path = Path(html_path).resolve()
    if not html_path.is_file():
        raise FileNotFoundError(html_path)
    png_path = Path(png_path)
    width, height = (int(x) for x in window)
    deadline = time.monotonic() + float(timeout)

    with tempfile.TemporaryDirectory(prefix="slopebal-chromium-",
                                     ignore_cleanup_errors=True) as profile:
        to_child_r, to_child_w = os.pipe()
        from_child_r, from_child_w = os.pipe()
        args = [
            exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
            f"--window-size={width},{height}", "--remote-debugging-pipe", "about:blank",
        ]
        proc = subprocess.Popen(
            [sys.executable, "-I", "-S", "-c", _TRAMPOLINE, str(to_child_r), str(from_child_w),
             *args],
            pass_fds=(to_child_r, from_child_w), stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
        )
        os.close(to_child_r)
        os.close(from_child_w)
        cdp = _DevToolsPipe(proc, from_child_r, to_child_w)
        try:
            target = cdp.call("Target.createTarget", {"url": "about:blank"}, deadline=deadline)
            session = cdp.call("Target.attachToTarget",
                               {"targetId": target["targetId"], "flatten": True},
                               deadline=deadline)["sessionId"]
            cdp.call("Page.enable", session=session, deadline=deadline)
            cdp.call("Emulation.setDeviceMetricsOverride",
                     {"width": width, "height": height, "deviceScaleFactor": 1,
                      "mobile": False}, session=session, deadline=deadline)
            cdp.call("Page.navigate", {"url": html_path.as_uri()}, session=session,
                     deadline=deadline)
            cdp.wait_event("Page.loadEventFired", session=session, deadline=deadline)
            left_ms = max(1.0, (deadline - time.monotonic()) * 1000.0 - 2000.0)
            t = "null" if replay_time is None else repr(float(replay_time))
            shown = cdp.call(
                "Runtime.evaluate",
                {"expression": _WAIT_AND_SEEK_JS % (t, repr(left_ms)), "awaitPromise": True,
                 "returnByValue": True},
                session=session, deadline=deadline,
            )
            if "exceptionDetails" in shown:
                raise RuntimeError(f"page script failed: {shown['exceptionDetails']}")
            value = shown["result"]["value"]
            if not value["ok"]:
                raise RuntimeError(f"{html_path.name}: {value['why']}")
            image = cdp.call("Page.captureScreenshot", {"format": "png"}, session=session,
                             deadline=deadline)
            png_path.parent.mkdir(parents=True, exist_ok=True)
            png_path.write_bytes(base64.b64decode(image["data"]))
        finally:
            try:
                cdp.call("Browser.close", deadline=time.monotonic() + 5)
            except (RuntimeError, TimeoutError, OSError, ValueError):
                pass
            _stop(proc)
            os.close(from_child_r)
            os.close(to_child_w)
    return Screenshot(png_path, float(value["duration"]), float(value["time"]), (width, height))
