"""Driving the study page in a real browser: the system's Chromium through Python's Playwright.

For the real-browser test, the fidelity measurement and screenshots. ``LabServer`` runs
``python -m experiments.lab`` as a child process on a free loopback port; ``chromium()``
launches the system Chromium (``$PHYSIM_CHROMIUM`` or ``chromium`` on PATH: Playwright's own
browser download is not used); ``start_study`` clicks through the instructions and the consent;
``play_trial`` plays one trial with real mouse down, move and up events (scripted: grab a puck,
drag it into another, throw it) and answers.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LabServer:
    """``python -m experiments.lab`` in a child process; ``url``, ``token``; ``stop(kill=False)``."""

    def __init__(self, db, study, token: str = "researcher-token", port: int = 0,
                 log=None):
        self.db, self.study, self.token = Path(db), str(study), token
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self._log = open(log, "ab") if log else subprocess.DEVNULL
        self.proc = None

    def start(self, timeout: float = 60.0) -> "LabServer":
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "experiments.lab", "--db", str(self.db), "--study", self.study,
             "--port", str(self.port), "--researcher-token", self.token],
            cwd=REPO, stdout=self._log, stderr=self._log)
        t0 = time.time()
        while time.time() - t0 < timeout:
            if self.proc.poll() is not None:
                raise RuntimeError(f"the lab server exited with {self.proc.returncode}")
            try:
                urllib.request.urlopen(self.url + "/api/study", timeout=2).read()
                return self
            except OSError:
                time.sleep(0.2)
        self.stop()
        raise RuntimeError(f"the lab server did not answer within {timeout} s")

    def stop(self, kill: bool = False) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL if kill else signal.SIGTERM)
            self.proc.wait(30)
        self.proc = None

    def admin(self, path: str) -> bytes:
        req = urllib.request.Request(self.url + path,
                                     headers={"Authorization": f"Bearer {self.token}"})
        return urllib.request.urlopen(req, timeout=60).read()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


def chromium_path() -> str:
    path = os.environ.get("PHYSIM_CHROMIUM") or shutil.which("chromium") \
        or shutil.which("chromium-browser")
    if not path:
        raise RuntimeError("no Chromium: apt-get install -y chromium (or set PHYSIM_CHROMIUM)")
    return path


def chromium(playwright, headless: bool = True):
    """The system Chromium under Playwright."""
    return playwright.chromium.launch(executable_path=chromium_path(), headless=headless,
                                      args=["--no-sandbox", "--disable-gpu"])


def start_study(page, url: str) -> None:
    """Open the study page, page through the instructions, agree to the consent."""
    page.goto(url)
    page.wait_for_selector("button")
    while page.get_by_role("button", name="Next").count():
        page.get_by_role("button", name="Next").click()
    page.get_by_role("button", name="I agree").click()


def _screen(page, xy):
    box = page.locator("#pw-canvas").bounding_box()
    return (box["x"] + xy[0] * box["width"] / 6.0, box["y"] + xy[1] * box["height"] / 4.0)


def _lab(page, what: str):
    return page.evaluate(f"window.physimLab && window.physimLab.{what}")


def drag_into(page, grab: int, target: int, moves: int = 12, throw: bool = True) -> bool:
    """Press on puck ``grab`` (0..3), drag it towards puck ``target`` in ``moves`` mouse moves
    one animation frame apart, push past it (a throw) and release. False if the trial ended."""
    if _lab(page, "phase") != "interactive":
        return False
    pos = _lab(page, "pos")
    page.mouse.move(*_screen(page, pos[grab]))
    page.mouse.down()
    for i in range(moves):
        if _lab(page, "phase") != "interactive":
            break
        pos = _lab(page, "pos")
        a, b = np.asarray(pos[grab]), np.asarray(pos[target])
        aim = b + (b - a) * (0.6 if throw and i >= moves - 3 else 0.0)
        aim = np.clip(aim, [0.3, 0.3], [5.7, 3.7])
        page.mouse.move(*_screen(page, aim), steps=2)
        page.wait_for_timeout(16)
    page.mouse.up()
    return _lab(page, "phase") == "interactive"


def answer_trial(page, rng) -> None:
    """Tick one random option of every question, a random confidence, submit, wait for the save."""
    page.wait_for_function("window.physimLab && window.physimLab.phase === 'judgment'",
                           timeout=120_000)
    names = page.evaluate("[...new Set([...document.querySelectorAll('#pw-judge input[type=radio]')]"
                          ".map(e => e.name))]")
    for name in names:
        opts = page.locator(f'#pw-judge input[name="{name}"]')
        opts.nth(int(rng.integers(opts.count()))).check()
    page.locator("#pw-conf").fill(str(int(rng.integers(0, 101))))
    page.locator("#pw-submit").click()
    page.wait_for_function("window.physimLab.phase === 'committed'", timeout=60_000)


def play_trial(page, rng, policy: str = "scripted") -> None:
    """One trial: wait out the passive window, then grab-drag-throw pucks into each other
    (scripted) or wave the mouse with random presses (random) until time is up; answer."""
    page.wait_for_function("window.physimLab && ['interactive', 'judgment']"
                           ".includes(window.physimLab.phase)", timeout=120_000)
    while _lab(page, "phase") == "interactive":
        if policy == "scripted":
            grab, target = rng.choice(4, 2, replace=False)
            drag_into(page, int(grab), int(target), moves=int(rng.integers(6, 20)))
            page.wait_for_timeout(int(rng.integers(50, 400)))
        else:
            page.mouse.move(*_screen(page, rng.uniform([0.3, 0.3], [5.7, 3.7])), steps=3)
            if rng.random() < 0.3:
                page.mouse.down()
            elif rng.random() < 0.3:
                page.mouse.up()
            page.wait_for_timeout(int(rng.integers(16, 120)))
    page.mouse.up()
    answer_trial(page, rng)


def study_file(path, **over) -> Path:
    """A short study JSON (physim's task, test conditions) with ``over`` replacing keys."""
    d = dict(name="browser", world="paper", question="each", conditions={"split": "test"},
             blocks=[{"task": "mass", "practice": 0, "trials": 1}], passive_frames=10,
             trial_frames=120, instructions=["<p>Hold the mouse button over a puck.</p>"])
    d.update(over)
    Path(path).write_text(json.dumps(d))
    return Path(path)


def screenshot(out, study=None) -> Path:
    """Play into a fresh temporary database and save a screenshot of a puck being dragged."""
    import tempfile

    from playwright.sync_api import sync_playwright
    with tempfile.TemporaryDirectory() as tmp:
        study = study or study_file(Path(tmp) / "study.json", trial_frames=600)
        with LabServer(Path(tmp) / "lab.sqlite", study) as server, sync_playwright() as pw:
            browser = chromium(pw)
            page = browser.new_page(viewport={"width": 760, "height": 560})
            start_study(page, server.url)
            page.wait_for_function("window.physimLab && window.physimLab.phase === 'interactive'")
            pos = _lab(page, "pos")
            page.mouse.move(*_screen(page, pos[0]))
            page.mouse.down()
            for _ in range(20):
                pos = _lab(page, "pos")
                page.mouse.move(*_screen(page, np.clip(pos[1], 0.3, 5.7)), steps=2)
                page.wait_for_timeout(16)
            page.screenshot(path=str(out))
            page.mouse.up()
            browser.close()
    return Path(out)


if __name__ == "__main__":
    import argparse
    ap = argparse.ArgumentParser(description="Save a screenshot of a trial being played "
                                             "(python -m experiments.lab.browser --screenshot PNG).")
    ap.add_argument("--screenshot", required=True)
    print(screenshot(ap.parse_args().screenshot))
