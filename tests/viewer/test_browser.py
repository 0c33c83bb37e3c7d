"""Must show: the decision viewer in headless Chromium draws a scene (not a blank page), lists
every hand in its GUI, and asks nothing of the network. Skipped without playwright or chromium
(CI: apt-get install -y chromium; pip install -e '.[viewer]')."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from decisions import write_synthetic
from PIL import Image

from fpte.pipeline.decision_file import load_decision_file
from fpte.robot import RobotModel

pytest.importorskip("viser", reason="the viewer extra (viser) is not installed")
pytest.importorskip("playwright", reason="playwright is not installed (pip install -e '.[viewer]')")


def _chromium() -> str:
    from fpte.viewer.screenshot import find_chromium

    exe = find_chromium()
    if exe is None:
        pytest.skip("no chromium executable (apt-get install -y chromium, or set FPTE_CHROMIUM)")
    return exe


def test_decision_in_headless_chromium(server: Any, tmp_path: Path) -> None:
    _chromium()
    from fpte.viewer.decision_view import show_decision
    from fpte.viewer.screenshot import screenshot
    from fpte.viewer.server import url

    k = 8
    robot = RobotModel.lbr4_allegro()
    view = show_decision(server, load_decision_file(write_synthetic(tmp_path / "d.npz", robot, k)), robot)
    view.stop.set()
    listed = f"Hands (fpte): {k} targets, {k} terminal"
    shot = screenshot(url(server), tmp_path / "shot.png", wait_text=listed, size=(1000, 700))
    assert listed in shot.text and "Decision on box_synthetic" in shot.text
    assert shot.external_requests == ()  # the client is served from this machine only
    img = np.asarray(Image.open(shot.path).convert("RGB"), dtype=float)
    assert img.shape == (700, 1000, 3)
    scene_area = img[100:, : int(0.6 * img.shape[1])]  # left of the GUI panel, below notices
    background = np.median(scene_area.reshape(-1, 3), axis=0)
    drawn = np.abs(scene_area - background).sum(axis=2) > 60
    assert drawn.mean() > 0.05, f"only {drawn.mean():.1%} of the scene area differs from the background"
    assert scene_area.std() > 10.0
