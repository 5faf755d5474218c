"""The viewer page in headless Chromium: the catheter and the vessel are on screen, the GUI shows the mode.

`cathlab viewer` runs as its own process on a loopback bus. The test publishes a synthetic
insertion (CatheterState / ContactForces / HapticForce / ServiceStatus) as the physics and forces
services would, and checks the page: catheter and vessel pixels (before and after the first
catheter state), the mode in the GUI, buttons that publish commands, the frame rate.

Chromium is the Debian package (``/usr/bin/chromium``), driven by Playwright with software WebGL
(SwiftShader). Screenshots are checked by counting pixels of the catheter's orange and of the
vessel's translucent red in the 3D view (the GUI panel on the right is left out).
"""
from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from protocol import ForceHandlingCommand, ServiceStatus, SimControl, encode, keys
from services._viewer_synth import SynthRun, messages
from services.runtime import Subscriber, free_endpoint, open_session, wait_alive

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
#: software WebGL (SwiftShader through ANGLE) and no background traffic
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--no-first-run", "--disable-default-apps", "--mute-audio"]
PANEL_PX = 420        # width of the GUI panel at the right of a 1280 px page
TOAST_PX = (170, 330)  # rows, columns of the top-left notification
ROOT = Path(__file__).resolve().parents[2]
SIM = "viewtest"


@contextmanager
def browser_page(width: int = 1280, height: int = 800) -> Iterator[Any]:
    """A Playwright page in headless Chromium; the browser is closed on exit."""
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory(prefix="cathlab-chromium-") as profile, sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS,
            viewport={"width": width, "height": height})
        try:
            yield context.pages[0] if context.pages else context.new_page()
        finally:
            context.close()


def colour_fractions(png: Path) -> dict[str, float]:
    """Fractions of the 3D-view pixels with the catheter's gold / the vessel's translucent red.

    The robot's clamp orange (230, 140, 38) and drive blue, the blue contact and green haptic
    arrows and the grey background fall in neither class.
    """
    import matplotlib.image as mpimg

    img = (mpimg.imread(png)[..., :3] * 255.0).astype(int)
    view = img[:, : img.shape[1] - PANEL_PX].copy()
    view[:TOAST_PX[0], :TOAST_PX[1]] = 255  # the "software WebGL" notice has a coloured stripe
    r, g, b = view[..., 0], view[..., 1], view[..., 2]
    gold = (r > 120) & (g > 0.78 * r) & (g < 0.96 * r) & (b < 0.32 * r)   # catheter (250, 210, 0), lit
    reddish = (r > 120) & (r - g > 25) & (r - b > 20) & (b > 0.4 * r)   # vessel (215, 60, 70) at 35 % on white
    return {"catheter": float(np.mean(gold)), "vessel": float(np.mean(reddish))}


def wait_text(page: Any, text: str, timeout_s: float = 30.0) -> None:
    """Wait until the page's text contains ``text`` (robust to elements being re-rendered)."""
    page.wait_for_function("t => document.body.innerText.includes(t)", arg=text, timeout=timeout_s * 1e3)


def wait_rendered(page: Any, text: str, timeout_s: float = 30.0) -> None:
    """Wait until the page shows ``text`` and the WebGL canvas has drawn a few more frames."""
    wait_text(page, text, timeout_s)
    page.wait_for_function(
        "() => new Promise(r => { let n = 0; const f = () => (++n > 3 ? r(true) : requestAnimationFrame(f)); f(); })",
        timeout=timeout_s * 1e3)


def screenshot_until(page: Any, path: Path, done: Any, timeout_s: float = 45.0) -> dict[str, float]:
    """Take screenshots until ``done(colour_fractions)`` holds (objects fade in); return the last fractions.

    Raises:
        AssertionError: not reached within ``timeout_s`` (the message holds the last fractions).
    """
    deadline = time.monotonic() + timeout_s
    while True:
        # software WebGL on a busy 2-core machine can take several seconds per screenshot
        page.screenshot(path=path, timeout=max(timeout_s, 30.0) * 1e3)
        fractions = colour_fractions(path)
        if done(fractions):
            return fractions
        if time.monotonic() > deadline:
            raise AssertionError(f"{path.name}: pixel classes never reached the expectation: {fractions}")
        page.wait_for_timeout(250)


@pytest.fixture()
def stack(tmp_path: Path) -> Iterator[tuple[zenoh.Session, str, subprocess.Popen[str]]]:
    """(bus session, page URL, viewer process) with the viewer connected to the session."""
    endpoint = free_endpoint()
    session = open_session(listen=[endpoint])
    port = int(free_endpoint().rsplit(":", 1)[1])
    proc = subprocess.Popen([sys.executable, "-m", "services.cli", "viewer", "--port", str(port), "--sim-id", SIM,
                             "--connect", endpoint], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        assert wait_alive(session, SIM, "viewer", timeout=40.0), "viewer did not come up"
        url = _printed_url(proc)
        yield session, url, proc
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        finally:
            if proc.poll() is None:
                proc.kill()
            session.close()


def _printed_url(proc: subprocess.Popen[str]) -> str:
    assert proc.stdout is not None
    for line in proc.stdout:  # the URL is printed before the liveliness token is declared
        if line.startswith("cathlab viewer: http://"):
            return line.split(": ", 1)[1].strip()
    raise AssertionError("cathlab viewer did not print its URL")


class Streamer:
    """Publishes the synthetic run in a loop (about real time) until stopped."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session, self.stop = session, threading.Event()
        self.items = [(k, encode(m)) for k, m in messages(SynthRun(n_steps=2400, speed=0.06), sim_id=SIM)
                      if m.step >= 1000]  # from just before the switch to mode 3
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        status = encode(ServiceStatus(service="physics", state="running", rate_hz=900.0, jitter_s=0.0, bad_messages=0,
                                      info={"step_rate_hz": 912.0, "real_time_factor": 0.91, "sim_time": 2.4}))
        while not self.stop.is_set():
            for i, (key, payload) in enumerate(self.items):
                self.session.put(key, payload)
                if i % 100 == 0:
                    self.session.put(keys.status(SIM, "physics"), status)
                    if self.stop.wait(0.025):  # <= 4k messages/s (~800 physics steps/s), paced
                        return

    def start(self) -> None:
        self.thread.start()

    def __enter__(self) -> "Streamer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        if self.thread.is_alive():
            self.thread.join(5)


@pytest.mark.timeout(150)
def test_viewer_process_shows_the_stream_and_its_buttons_send_commands(
        stack: tuple[zenoh.Session, str, subprocess.Popen[str]], tmp_path: Path) -> None:
    session, url, _ = stack
    commands = Subscriber(session, keys.topic(SIM, "viewer", "force_command"), ForceHandlingCommand)
    controls = Subscriber(session, keys.topic(SIM, "viewer", "control"), SimControl)
    viewer_status = Subscriber(session, keys.status(SIM, "viewer"), ServiceStatus)
    with Streamer(session) as streamer, browser_page() as page:
        page.goto(url)
        wait_rendered(page, "no haptic force yet")
        before = screenshot_until(page, tmp_path / "before.png", lambda f: f["vessel"] > 0.003)
        streamer.start()
        wait_rendered(page, "Mode 3")                      # the GUI shows the mode reported by HapticForce
        wait_text(page, "912 Hz")                         # physics/status: step rate
        after = screenshot_until(page, tmp_path / "viewer.png", lambda f: f["catheter"] > 5e-4 and f["vessel"] > 0.003)
        page.get_by_role("button", name="2", exact=True).first.click()   # "Mode" row
        page.get_by_role("button", name="pause", exact=True).click()
        command = commands.wait(timeout=10.0)
        control = controls.wait(timeout=10.0)
        status = viewer_status.wait(lambda s: s.state == "running" and s.rate_hz > 0, timeout=10.0)
    assert before["catheter"] == 0.0, before                 # the control: vessel, no catheter yet
    assert after["catheter"] > 5e-4 and after["vessel"] > 0.003, after
    assert command is not None and command.mode == 2 and command.grouping == -1
    assert control is not None and control.command == "pause"
    assert status is not None and status.rate_hz >= 30.0, status   # the issue: >= 30 Hz
