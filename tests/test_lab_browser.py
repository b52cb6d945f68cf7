"""The study page in a real browser: Debian's Chromium, driven by Playwright with real mouse
down, move and up events. The test pages through the instructions and the consent, drags puck
1 into puck 2, answers, and checks what the database holds; the observer, run over the
recorded frames, gains target bits from them. It saves a screenshot of the trial."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

import physim
from experiments.lab import read_games
from experiments.lab.browser import LabServer, answer_trial, drag_into, start_study, study_file
from physim.hypotheses import reference_space
from physim.observer import ObserverConfig
from physim.recorded import score_log

pytestmark = pytest.mark.skipif(shutil.which("chromium") is None,
                                reason="no chromium (apt-get install -y chromium; .ci/run does)")


def test_a_person_drags_a_puck_into_another_and_the_trial_is_stored(tmp_path):
    from playwright.sync_api import sync_playwright

    study = study_file(tmp_path / "study.json", passive_frames=20, trial_frames=340,
                       instructions=["<p>Page one</p>", "<p>Page two</p>"])
    db = tmp_path / "lab.sqlite"
    rng = np.random.default_rng(0)
    with LabServer(db, study, log=tmp_path / "server.log") as server, sync_playwright() as pw:
        from experiments.lab.browser import chromium
        browser = chromium(pw)
        page = browser.new_page(viewport={"width": 900, "height": 720})
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        start_study(page, server.url)
        page.wait_for_function("window.physimLab && window.physimLab.phase === 'interactive'",
                               timeout=30_000)
        drags = 0
        while page.evaluate("window.physimLab.phase") == "interactive":
            drag_into(page, 0, 1, moves=14)  # puck 1 into puck 2, again until time is up
            drags += 1
        assert drags >= 1
        page.screenshot(path=str(tmp_path / "trial.png"))
        answer_trial(page, rng)
        browser.close()
        assert errors == []
    assert (tmp_path / "trial.png").stat().st_size > 5000
    logs = read_games(db)
    assert len(logs) == 1
    g = logs[0]
    assert g.n_frames == 361 and g.meta["complete"] and g.meta["answer"]["masses"]
    assert 0 <= g.meta["confidence"]["mass"] <= 100 and g.meta["answers"]["mass"]
    # the page grabs the puck under the cursor at the press: puck 1, or another that moved
    # under it while a loaded machine delayed the press
    k = int(np.bincount(g.held, minlength=5)[1:].argmax()) + 1
    assert not g.held[:20].any() and (g.held == k).sum() > 20  # after the passive window only
    assert g.button[g.held > 0].all()
    # the drag brought the held puck into contact with another
    gaps = np.linalg.norm(g.pos[:, [k - 1]] - g.pos, axis=-1)
    gaps[:, k - 1] = np.inf
    assert gaps.min() < 0.51
    assert np.all(np.diff(g.time_ms) >= 0)
    assert len(g.meta["client"]["frame_ms"]) > 100
    # the observer over the recorded frames learns about the target (mass) from them
    score = score_log(physim.WorldConfig(), ObserverConfig(), reference_space(), g)
    lm, _ = score.mass_force_marginals(reference_space())
    p = np.exp(lm)
    entropy = -(p * np.where(p > 0, lm, 0.0)).sum(-1) / np.log(2)
    assert entropy[0] - entropy[-1] > 0.0
    assert score.truth >= 0 and score.log_posterior[-1, score.truth] > score.log_posterior[0, score.truth]


@pytest.mark.slow
def test_a_page_open_through_a_server_kill_plays_the_trial_again(tmp_path):
    """kill -9 of the server mid-trial, then a restart: the page's next upload is refused as
    incomplete, the page says so and plays the same plan slot again, and that attempt commits."""
    from playwright.sync_api import sync_playwright

    from experiments.lab.browser import chromium, play_trial
    study = study_file(tmp_path / "study.json", passive_frames=10, trial_frames=240)
    db = tmp_path / "lab.sqlite"
    rng = np.random.default_rng(1)
    server = LabServer(db, study, log=tmp_path / "server.log").start()
    try:
        with sync_playwright() as pw:
            browser = chromium(pw)
            page = browser.new_page(viewport={"width": 900, "height": 720})
            start_study(page, server.url)
            page.wait_for_function("window.physimLab && window.physimLab.phase === 'interactive'",
                                   timeout=30_000)
            page.wait_for_function("window.physimLab.step > 80")  # a chunk is stored
            server.stop(kill=True)
            server.start()
            page.wait_for_function("window.physimLab.phase === 'judgment'", timeout=60_000)
            page.locator('#pw-judge input[name="m0"]').first.check()
            for k in range(1, 4):
                page.locator(f'#pw-judge input[name="m{k}"]').first.check()
            page.locator("#pw-submit").click()
            page.wait_for_function("window.physimLab.phase === 'restart' || "
                                   "window.physimLab.phase === 'passive'", timeout=60_000)
            play_trial(page, rng)
            browser.close()
    finally:
        server.stop()
    games = read_games(db, include_incomplete=True)
    assert [(g.meta["trial_index"], g.meta["attempt"], g.meta["complete"]) for g in games] == \
        [(0, 0, False), (0, 1, True)]
    assert games[1].n_frames == 251 and 60 <= games[0].n_frames < 251


@pytest.mark.slow
def test_a_bramley2018_trial_played_in_the_browser_is_scored_as_the_imports_are(tmp_path):
    """A bramley2018 trial (their world, A and B, the A-B question) played in Chromium goes
    through experiments.score_humans.score_games, the code that scores the imported
    recordings of Bramley et al., in physim.bramley's world and space."""
    from playwright.sync_api import sync_playwright

    from experiments.lab.browser import chromium, play_trial
    from experiments.lab.study import STUDIES
    from experiments.score_humans import score_games
    import json
    d = json.loads((STUDIES / "bramley2018.json").read_text())
    d.update(blocks=[{"task": "force", "practice": 0, "trials": 1}], trial_frames=300)
    study = tmp_path / "study.json"
    study.write_text(json.dumps(d))
    db = tmp_path / "lab.sqlite"
    with LabServer(db, study, log=tmp_path / "server.log") as server, sync_playwright() as pw:
        browser = chromium(pw)
        page = browser.new_page(viewport={"width": 900, "height": 720})
        start_study(page, server.url)
        play_trial(page, np.random.default_rng(2), "scripted")
        browser.close()
    (g,) = read_games(db)
    assert g.world == "bramley2018" and g.task == "force" and g.n_frames == 301
    assert set(np.unique(g.forces)) <= {-3.0, 0.0, 3.0} and set(g.masses[2:]) == {1.0}
    assert g.meta["answers"]["force"] in ("attract", "none", "repel")
    trials, windows = score_games([g])
    assert trials[0]["world"] == "bramley2018" and trials[0]["target_bits"] > 0
    assert trials[0]["force_answer"] == g.meta["answers"]["force"]
    assert len(windows) == 31
