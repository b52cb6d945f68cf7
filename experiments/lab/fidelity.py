"""Replay fidelity: does physim predict what the browser's engine showed?

``python -m experiments.lab.fidelity --play 24 --out runs/lab_fidelity`` plays 24 scripted
trials (grab, drag into another puck, throw) in headless Chromium through the study page into
``OUT/lab.sqlite``, then measures; ``--db DB`` measures the committed trials of an existing
database instead. It prints:

* windows: from each 10-frame window's recorded start state (frames 0, 10, 20, ...), physim
  steps 10 frames under the true masses and forces with the recorded cursor and held puck of
  each frame (``physim.step``, so a grab or a release inside a window is replayed where it
  happened); a window's error is the largest distance of any puck from the recorded frames.
  The share of windows within 1 cm, the median, p99 and max.
* the same for the windows that hold a puck-puck collision or a wall contact.
* drift: the whole trial from its start state with no resync: the largest distance over the
  trial and at its last frame (median and max over trials). Collisions make this chaotic, so
  it grows with the trial's length; it says how long a replay stays true without resync.
* frame time: median and p99 of the intervals between the page's ``requestAnimationFrame``
  timestamps, over all stored trials; how many physics steps the animation frames ran; and
  wall time per simulated second (1 when the world kept pace with the clock).
  ``--cpu-throttle 6`` plays on a page slowed down six times (DevTools' CPU throttling).
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from pathlib import Path

import jax
import numpy as np

import physim
from experiments.lab.games import read_games
from physim.gamelog import GameLog
from experiments.replay_fidelity import world_of

WINDOW = 10


@functools.partial(jax.jit, static_argnums=0)
def _replay(cfg, pos, vel, masses, forces, held, cursor):
    """pos, vel [B, 4, 2]; masses [B, 4]; forces [B, 4, 4]; held int [T, B]; cursor [T, B, 2]
    -> positions after each step [T, B, 4, 2]."""
    def body(s, x):
        s = physim.step(cfg, s, masses, forces, x[0], x[1])
        return s, s.pos
    _, out = jax.lax.scan(body, physim.PuckState(pos=pos, vel=vel).with_solver_state(),
                          (held, cursor))
    return out


def window_errors(games: list[GameLog], window: int = WINDOW) -> np.ndarray:
    """The largest puck distance (m) of every window of every game, [W], each game in its
    own world (games grouped by world preset, in order)."""
    out = []
    for world in dict.fromkeys(g.world for g in games):
        group = [g for g in games if g.world == world]
        out.append(_window_errors(group, world_of(group[0]), window))
    return np.concatenate(out)


def _window_errors(games: list[GameLog], cfg, window: int) -> np.ndarray:
    starts = [(g, t) for g in games for t in range(0, g.n_frames - window, window)]
    if not starts:
        raise ValueError("window_errors: no game holds a whole window")
    pos = np.stack([g.pos[t] for g, t in starts])
    vel = np.stack([g.vel[t] for g, t in starts])
    masses = np.stack([g.masses for g, _ in starts])
    forces = np.stack([g.forces for g, _ in starts])
    held = np.stack([g.held[t:t + window] for g, t in starts], 1).astype(np.int32)
    cursor = np.stack([g.cursor[t:t + window] for g, t in starts], 1)
    pred = np.asarray(_replay(cfg, pos, vel, masses, forces, held, cursor))
    rec = np.stack([g.pos[t + 1:t + 1 + window] for g, t in starts], 1)
    return np.linalg.norm(pred - rec, axis=-1).max(axis=(0, 2))


def window_contacts(games: list[GameLog], window: int = WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """Per window, in window_errors' order: (a puck-puck contact, a puck-wall contact) at any
    of its recorded frames (centres within 2 r + 1 cm; a puck within r + 2 cm of a wall face)."""
    pair, wall = [], []
    for world in dict.fromkeys(g.world for g in games):
        for g in (g for g in games if g.world == world):
            cfg = world_of(g)
            x0, x1, y0, y1 = cfg.interior
            for t in range(0, g.n_frames - window, window):
                p = g.pos[t:t + window + 1]
                d = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1) + np.eye(4) * 9
                pair.append(bool((d < 2 * cfg.radius + 0.01).any()))
                gap = np.minimum.reduce([p[..., 0] - x0, x1 - p[..., 0], p[..., 1] - y0,
                                         y1 - p[..., 1]])
                wall.append(bool((gap < cfg.radius + 0.02).any()))
    return np.asarray(pair), np.asarray(wall)


def drift(game: GameLog) -> np.ndarray:
    """Largest puck distance (m) at every frame 1..T-1 of a replay from frame 0, no resync."""
    cfg = world_of(game)
    t = game.n_frames - 1
    pred = np.asarray(_replay(cfg, game.pos[:1], game.vel[:1], game.masses[None],
                              game.forces[None], game.held[:t, None].astype(np.int32),
                              game.cursor[:t, None]))[:, 0]
    return np.linalg.norm(pred - game.pos[1:], axis=-1).max(axis=-1)


def play(out: Path, n: int, trial_frames: int, seed: int, study=None,
         cpu_throttle: float = 1.0) -> Path:
    """n scripted trials in headless Chromium into out/lab.sqlite (one participant) of a
    short study of physim's task, or of the study file ``study`` (its first n trials)."""
    from playwright.sync_api import sync_playwright

    from experiments.lab.browser import LabServer, chromium, play_trial, start_study, study_file
    out.mkdir(parents=True, exist_ok=True)
    db = out / "lab.sqlite"
    for p in out.glob("lab.sqlite*"):
        p.unlink()
    if study is None:
        study = study_file(out / "study.json", name="fidelity", conditions={"split": "train"},
                           blocks=[{"task": "mass", "practice": 0, "trials": n}],
                           passive_frames=20, trial_frames=trial_frames)
    rng = np.random.default_rng(seed)
    with LabServer(db, study, log=out / "server.log") as server, sync_playwright() as pw:
        browser = chromium(pw)
        page = browser.new_page(viewport={"width": 900, "height": 720})
        if cpu_throttle != 1.0:  # DevTools' CPU slowdown: a slow machine's display
            page.context.new_cdp_session(page).send("Emulation.setCPUThrottlingRate",
                                                    {"rate": cpu_throttle})
        start_study(page, server.url)
        for i in range(n):
            t0 = time.time()
            play_trial(page, rng, "scripted")
            print(f"  trial {i + 1}/{n} played in {time.time() - t0:.1f} s", flush=True)
        page.screenshot(path=str(out / "last_trial.png"))
        browser.close()
    return db


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", help="measure this study database's committed trials")
    ap.add_argument("--play", type=int, default=0, help="first play N scripted browser trials")
    ap.add_argument("--out", default="runs/lab_fidelity", help="folder for --play")
    ap.add_argument("--trial-frames", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cpu-throttle", type=float, default=1.0,
                    help="with --play: slow the page's CPU down by this factor (DevTools)")
    ap.add_argument("--study", default=None,
                    help="with --play: play the first N trials of this study file instead")
    args = ap.parse_args(argv)
    if bool(args.db) == bool(args.play):
        ap.error("give either --db DB or --play N")
    db = Path(args.db) if args.db else play(Path(args.out), args.play, args.trial_frames, args.seed,
                                                args.study, args.cpu_throttle)
    games = read_games(db)
    if not games:
        raise SystemExit(f"no committed trials in {db}")
    err = window_errors(games)
    print(f"{len(games)} trials, {sum(g.n_frames for g in games)} frames, {len(err)} windows "
          f"of {WINDOW} frames from {db}")
    print(f"  windows within 1 cm: {np.mean(err < 0.01):.2%}; error median {np.median(err):.2e} m,"
          f" p99 {np.quantile(err, 0.99):.2e} m, max {err.max():.3e} m")
    pair, wall = window_contacts(games)
    for name, m in (("a puck-puck collision", pair), ("a wall contact", wall)):
        if m.any():
            print(f"  windows with {name}: {m.sum()} ({m.mean():.0%}); within 1 cm "
                  f"{np.mean(err[m] < 0.01):.2%}, p99 {np.quantile(err[m], 0.99):.2e} m, "
                  f"max {err[m].max():.3e} m")
    d = [drift(g) for g in games]
    dmax, dend = np.array([x.max() for x in d]), np.array([x[-1] for x in d])
    print(f"  whole-trial drift (no resync, {games[0].n_frames} frames): largest distance "
          f"median {np.median(dmax):.3f} m, max {dmax.max():.3f} m; at the last frame median "
          f"{np.median(dend):.3f} m; frames until the first 1 cm: median "
          f"{np.median([np.argmax(x >= 0.01) if (x >= 0.01).any() else len(x) for x in d]):.0f}")
    ft = np.concatenate([np.asarray(g.meta["client"].get("frame_ms", []), float) for g in games])
    if ft.size:
        print(f"  animation frames: {ft.size}, interval median {np.median(ft):.2f} ms, p99 "
              f"{np.quantile(ft, 0.99):.2f} ms")
    hist = {}
    for g in games:
        for k, v in g.meta["client"].get("steps_per_frame", {}).items():
            hist[int(k)] = hist.get(int(k), 0) + v
    if hist:
        total = sum(hist.values())
        print("  steps per animation frame: " + ", ".join(
            f"{k}: {v / total:.1%}" for k, v in sorted(hist.items())))
    pace = [(g.time_ms[-1] - g.time_ms[0]) / ((g.n_frames - 1) * 1000 / 60) for g in games]
    print(f"  wall time per simulated second: median {np.median(pace):.3f}, max {max(pace):.3f}")
    held = np.concatenate([g.held for g in games])
    print(f"  frames with a puck held: {np.mean(held > 0):.1%}")
    print(json.dumps(dict(windows=int(len(err)), within_1cm=float(np.mean(err < 0.01)),
                          median=float(np.median(err)), p99=float(np.quantile(err, 0.99)),
                          max=float(err.max()))))


if __name__ == "__main__":
    main()
