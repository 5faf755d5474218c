"""The viewer and the recorder on a real lockstep stack (`cathlab up --clock lockstep`, real processes).

One stack run (mock stylus pushing the catheter into the default `curved` vessel) serves both
checks: the viewer page in headless Chromium shows the catheter and the vessel and the force mode,
a mode button on the page switches the forces service (the new mode comes back in HapticForce and
shows on the page), and the recording of that run reads back with the `mcap` library — every
message decodable, in lockstep order.
"""
from __future__ import annotations

import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from protocol import ContactForces, ForceHandlingCommand, HapticForce, StepTick, decode_any
from services._viewer_mcap import iter_recording
from services.runtime import open_session, wait_alive
from tests.services.test_viewer_browser import ROOT, browser_page, screenshot_until, wait_rendered, wait_text
from tests.stack.harness import StackRun, trajectory_csv

pytestmark = pytest.mark.timeout(420)
#: for each wait on the page (software WebGL can take seconds per frame while the stack runs)
PAGE_TIMEOUT_S = 60.0

#: clutch held from 0.05 s, stylus pushed 600 mm along -Z_D over 3 s (= 30 mm of insertion)
PUSH = [(0.0, 0, 0, 0, 0), (0.05, 0, 0, 0, 1), (3.0, 0, 0, -600, 1), (60.0, 0, 0, -600, 1)]


def _start_viewer(run: StackRun, port: int) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "services.cli", "viewer", "--port", str(port),
                             "--sim-id", run.sim_id, "--connect", run.endpoint()],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _url(proc: subprocess.Popen[str]) -> str:
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith("cathlab viewer: http://"):
            return line.split(": ", 1)[1].strip()
    raise AssertionError("cathlab viewer did not print its URL")


def test_viewer_on_a_lockstep_stack_and_its_recording(tmp_path: Path) -> None:
    from services.runtime import free_endpoint

    # A lockstep stack steps as fast as its processes can: on a 2-core machine it would take the CPU
    # from the browser's software WebGL, so it runs at a lower priority (nice) than the page. The test
    # stops the stack itself; the duration is only a backstop.
    run = StackRun(tmp_path, trajectory=trajectory_csv(PUSH), duration=400, args=["--no-fmu"],
                   prefix=["nice", "-n", "15"])
    viewer = None
    try:
        run.wait_started()
        session = open_session(connect=[run.endpoint()])
        viewer = _start_viewer(run, int(free_endpoint().rsplit(":", 1)[1]))
        try:
            assert wait_alive(session, run.sim_id, "viewer", timeout=40.0), "viewer did not come up"
        finally:
            session.close()
        url = _url(viewer)
        with browser_page() as page:
            # software WebGL next to a lockstep stack on 2 cores: the page can take a minute to settle
            page.goto(url, timeout=PAGE_TIMEOUT_S * 1e3)
            wait_rendered(page, "Mode 1", PAGE_TIMEOUT_S)  # the scene's mode, as reported by the forces service
            wait_text(page, "tip cluster", PAGE_TIMEOUT_S)
            wait_text(page, "real-time factor", PAGE_TIMEOUT_S)
            pixels = screenshot_until(page, tmp_path / "lockstep.png",
                                      lambda f: f["catheter"] > 3e-4 and f["vessel"] > 0.003, timeout_s=90.0)
            # round trip: the page's button -> viewer/force_command -> forces service -> HapticForce -> page
            assert run.proc.poll() is None, f"the stack stopped before the click:\n{run.stderr()[-2000:]}"
            page.get_by_role("button", name="3", exact=True).first.click(timeout=PAGE_TIMEOUT_S * 1e3)
            wait_text(page, "Mode 3", PAGE_TIMEOUT_S)
    finally:
        if viewer is not None:
            viewer.terminate()
            viewer.wait(timeout=15)
        run.stop()
    assert pixels["catheter"] > 3e-4 and pixels["vessel"] > 0.003, pixels

    records = list(iter_recording(run.mcap))
    msgs = [decode_any(r.payload) for r in records]            # every recorded payload decodes
    kinds = Counter(type(m).__name__ for m in msgs)
    for name in ("StepTick", "ContactForces", "BaseWrench", "CatheterState", "HapticForce", "GripperPose"):
        assert kinds[name] > 10, kinds
    assert any(isinstance(m, ForceHandlingCommand) and m.mode == 3 for m in msgs)  # the click, recorded
    ticks = [m.step for m in msgs if isinstance(m, StepTick)]
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))  # every step once, in order
    contacts = {m.step for m in msgs if isinstance(m, ContactForces)}
    haptic = {m.step for m in msgs if isinstance(m, HapticForce)}
    assert set(ticks[1:-1]) <= contacts and set(ticks[1:-1]) <= haptic  # lockstep: one of each per step
    per_key: dict[str, list[int]] = {}
    for rec, msg in zip(records, msgs):
        per_key.setdefault(rec.key, []).append(msg.seq)
    for key, seqs in per_key.items():                           # each publisher's messages in order
        assert np.all(np.diff(seqs) > 0), key
