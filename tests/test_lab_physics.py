"""Physics on both sides of the lab: the browser's engine (lab/src/physics.js, run in node)
against physim, and bot participants whose uploads follow physim's frame convention.

Both compare with ``experiments.lab_bot._window`` (10 physim steps of one world), so this file
compiles one physim program."""

from __future__ import annotations

import asyncio

import httpx
import numpy as np
import pytest

import physim
from experiments import lab_bot, replay_fidelity
from experiments.lab import read_games
from experiments.lab.app import create_app
from experiments.lab.engines import ENGINES, node_rollout, scene_dicts
from experiments.lab.study import parse_study
from physim import bramley
from physim.scenes import Scenes

STUDY = dict(name="bots", world="paper", question="each", conditions={"split": "test"},
             blocks=[{"task": "mass", "practice": 0, "trials": 1},
                     {"task": "force", "practice": 0, "trials": 1}],
             passive_frames=20, trial_frames=150)


def scenes(seed: int, n: int, frames: int = 10) -> Scenes:
    """physim.scenes.random_scenes' recipe in numpy (no program to compile): pucks anywhere,
    overlaps allowed, up to 3 m/s, masses 1-3, forces -3/0/3, a random puck (or none) pulled
    along a straight cursor path."""
    rng = np.random.default_rng(seed)
    pos = np.stack([rng.uniform(0.45, 5.55, (n, 4)), rng.uniform(0.45, 3.55, (n, 4))], -1)
    f = np.zeros((n, 4, 4))
    iu = np.triu_indices(4, 1)
    f[:, iu[0], iu[1]] = rng.choice([-3.0, 0.0, 3.0], (n, 6))
    a, b = rng.uniform([0.25, 0.25], [5.75, 3.75], (2, n, 2))
    path = a[:, None] + (b - a)[:, None] * np.linspace(0, 1, frames)[None, :, None]
    return Scenes(pos, rng.uniform(-3, 3, (n, 4, 2)), rng.choice([1.0, 2.0, 3.0], (n, 4)),
                  f + np.swapaxes(f, 1, 2), rng.integers(0, 5, n), path)


def physim_window(cfg, pos, vel, masses, forces, held, cursor):
    """physim's positions after each of len(cursor) steps from a fresh state [T, 4, 2]."""
    s = physim.PuckState(pos=np.asarray(pos, np.float32),
                         vel=np.asarray(vel, np.float32)).with_solver_state()
    _, p, _ = lab_bot._window(cfg, s, np.asarray(masses, np.float32),
                              np.asarray(forces, np.float32), np.int32(held),
                              np.asarray(cursor, np.float32))
    return np.asarray(p, np.float64)


@pytest.mark.parametrize("cfg", [physim.WorldConfig(),
                                 pytest.param(bramley.WORLD, marks=pytest.mark.slow)],
                         ids=["paper", "bramley2018"])
def test_physics_js_matches_physim_over_10_frames(cfg):
    sc = scenes(11, 48)
    js = node_rollout(ENGINES["physics.js"], cfg, scene_dicts(sc))
    ref = np.stack([physim_window(cfg, sc.pos[i], sc.vel[i], sc.masses[i], sc.forces[i],
                                  sc.obj[i], sc.path[i]) for i in range(sc.n)])
    err = np.linalg.norm(js - ref, axis=-1).max(axis=(1, 2))
    assert np.all(err < 0.01), err.max()
    assert np.median(err) < 1e-5
    # the scenes do exercise collisions and walls: the pucks' paths are not straight lines
    straight = sc.pos[:, None] + np.arange(1, 11)[None, :, None, None] / 60.0 * sc.vel[:, None]
    assert np.mean(np.linalg.norm(js - straight, axis=-1).max(axis=(1, 2)) > 0.05) > 0.3


def test_bots_play_a_study_and_their_frames_replay_in_physim(tmp_path):
    app = create_app(tmp_path / "lab.sqlite", parse_study(STUDY), "rt")
    args = lab_bot.parse_args(["--url", "http://lab", "--participants", "3",
                               "--policy", "scripted"])
    stats = asyncio.run(lab_bot.run(args, transport=httpx.ASGITransport(app=app)))
    assert stats["errors"] == [] and stats["trials"] == 6
    assert len(stats["latency"]) == 6 * 3  # 171 rows: three chunks (60, 60, 51)
    logs = read_games(tmp_path / "lab.sqlite")
    assert len(logs) == 6 and {g.task for g in logs} == {"mass", "force"}
    assert all(g.n_frames == 171 for g in logs)
    assert any(g.held.max() > 0 for g in logs)  # the scripted bot grabs pucks
    assert all(not g.held[:20].any() for g in logs)  # not during the passive window
    # row t holds the state before step t and what step t applied: physim carried through the
    # trial from its first row, window by window as the bot steps it (warm-start impulses
    # kept), with the recorded held puck and cursor of every window, gives every row exactly
    for g in logs:
        assert np.array_equal(carried_rows(g), g.pos[1:])
    # replay_fidelity starts each window fresh from its recorded row: exact where no puck is in
    # contact at the start (a contact's warm-start impulse is not in the record)
    err, contact = [], []
    for g in logs:
        starts, _ = replay_fidelity.windows(g, lab_bot.WINDOW)
        err.append(replay_fidelity.window_errors(g, lab_bot.WINDOW, box2d=False)[1])
        contact.append([in_contact(g, s) for s in starts])
    err, contact = np.concatenate(err), np.concatenate(contact)
    assert len(err) == 6 * 17 and np.mean(~contact) > 0.3
    assert err[~contact].max() < 1e-3


def carried_rows(g) -> np.ndarray:
    """physim's positions after every step of a bot's trial [T - 1, 4, 2], carried from its
    first row in the bot's windows (lab_bot.WINDOW steps with one held puck each)."""
    cfg = replay_fidelity.world_of(g)
    s = physim.PuckState(pos=g.pos[0].astype(np.float32),
                         vel=g.vel[0].astype(np.float32)).with_solver_state()
    cursor = g.cursor.astype(np.float32)
    out = []
    for a in range(0, g.n_frames - 1, lab_bot.WINDOW):
        s, p, _ = lab_bot._window(cfg, s, np.asarray(g.masses, np.float32),
                                  np.asarray(g.forces, np.float32), np.int32(g.held[a]),
                                  cursor[a:a + lab_bot.WINDOW])
        out.append(np.asarray(p, np.float64))
    return np.concatenate(out)


def in_contact(g, s: int) -> bool:
    """Whether, in row s, two pucks or a puck and a wall are within replay_fidelity.TOUCH of
    touching."""
    gap = replay_fidelity.min_gap(replay_fidelity.world_of(g), g.pos[s])
    return bool(gap < replay_fidelity.TOUCH)
