"""How closely physim (and pybox2d) replay recorded games: 10-frame windows from the record.

    python -m experiments.replay_fidelity --import-bramley FILE.json --truth FILE.csv
        [--window 10] [--out DIR] [--no-box2d]
    python -m experiments.replay_fidelity --logs GAMES.npz [...]

For every window of R frames that starts at frame w * R, both engines start from the
recorded state (fresh solver state), follow the recorded held puck and cursor with the true
masses and forces, in the game's world preset (``physim.bramley.WORLD`` for
``bramley2018``), and are compared with the recorded frames: the window's error is the largest
distance between a simulated and a recorded puck over its R frames. Windows are grouped as

* ``free``: nothing held, and no contact in the record: no puck's velocity jumps by more than
  :data:`KICK` between two frames, and no two pucks (or a puck and a wall) come within
  :data:`TOUCH` of touching in a recorded frame;
* ``touch``: nothing held, no jump, but a puck within :data:`TOUCH` of another or of a wall
  (resting or sliding contact);
* ``collision``: nothing held, and a velocity jump (a bounce);
* ``held``: a puck is held during some step of the window.

A third row, ``physim_jittered_start``, compares physim with itself started from the
recorded state jittered within its mm rounding: what the rounding alone moves. Prints one
JSON line per engine and group (count, share within 1 cm, median, p99, max, in
metres), and with ``--out`` writes them to ``DIR/replay_fidelity.json``.
"""

from __future__ import annotations

import argparse
import functools
import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from physim import bramley
from physim.atomic_files import atomic_write_text
from physim.gamelog import GameLog, load_logs
from physim.physics.config import WorldConfig
from physim.recorded import world_preset
from physim.physics.state import PAIRS, PuckState
from physim.physics.stepper import rollout_flat

GROUPS = ("free", "touch", "collision", "held")
KICK = 0.2
"""m/s: a recorded velocity change in one frame above this is a collision. The pairwise forces
change a velocity by at most 0.08 m/s per frame (Bramley's strongest, at contact distance) and
damping by under 0.01."""
TOUCH = 0.01
"""m: pucks (or a puck and a wall face) closer than this in a recorded frame are in contact."""


def world_of(log: GameLog) -> WorldConfig:
    """The WorldConfig of a log's world preset; ValueError for an unknown one."""
    return world_preset(log.world)[0]


def windows(log: GameLog, r: int):
    """Start frames [W] of the full windows, and each window's group (str [W])."""
    cfg = world_of(log)
    starts = np.arange((log.n_frames - 1) // r) * r
    groups = []
    for s in starts:
        if np.any(log.held[s:s + r] > 0):
            groups.append("held")
            continue
        pos, vel = log.pos[s:s + r + 1], log.vel[s:s + r + 1]
        # a collision changes a velocity by more than the forces and damping can in a frame
        if np.any(np.linalg.norm(np.diff(vel, axis=0), axis=-1) > KICK):
            groups.append("collision")
            continue
        groups.append("touch" if np.any(min_gap(cfg, pos) < TOUCH) else "free")
    return starts, np.array(groups)


def min_gap(cfg: WorldConfig, pos) -> np.ndarray:
    """The smallest gap (m) between two pucks or between a puck and a wall, per frame of
    positions pos [..., 4, 2] -> [...]."""
    pos = np.asarray(pos)
    x0, x1, y0, y1 = cfg.interior
    pair = np.minimum.reduce([np.linalg.norm(pos[..., i, :] - pos[..., j, :], axis=-1)
                              for i, j in PAIRS]) - 2 * cfg.radius
    wall = np.minimum.reduce([pos[..., 0] - x0, x1 - pos[..., 0], pos[..., 1] - y0,
                              y1 - pos[..., 1]]).min(-1) - cfg.radius
    return np.minimum(pair, wall)


@functools.partial(jax.jit, static_argnums=0)
def _physim_windows(cfg, pos, vel, masses, forces, held, cursor):
    _, (p, _) = rollout_flat(cfg, PuckState(pos=pos, vel=vel), masses, forces, held, cursor)
    return jnp.swapaxes(p, 0, 1)  # [N, R, 4, 2]


def rounding_errors(log: GameLog, r: int, seed: int = 0, half_step: float = 5e-4):
    """Per window: how far physim's own 10-frame prediction moves when its start state is
    jittered within the record's rounding (uniform +-``half_step`` m and m/s, a mm rounding):
    (group [W], distance [W]); what the rounding alone can explain."""
    cfg = world_of(log)
    starts, groups = windows(log, r)
    steps = starts[:, None] + np.arange(r)
    cursor = jnp.asarray(np.nan_to_num(log.cursor).astype(np.float32)[steps])
    n = len(starts)
    rng = np.random.RandomState(seed)
    args = (jnp.broadcast_to(jnp.asarray(log.masses), (n, 4)),
            jnp.broadcast_to(jnp.asarray(log.forces), (n, 4, 4)),
            jnp.asarray(log.held[steps], jnp.int32), cursor)
    jitter = lambda a: (a + rng.uniform(-half_step, half_step, a.shape)).astype(np.float32)  # noqa: E731
    base = np.asarray(_physim_windows(cfg, jnp.asarray(log.pos[starts]),
                                      jnp.asarray(log.vel[starts]), *args))
    moved = np.asarray(_physim_windows(cfg, jnp.asarray(jitter(log.pos[starts])),
                                       jnp.asarray(jitter(log.vel[starts])), *args))
    return groups, np.linalg.norm(base - moved, axis=-1).max(axis=(1, 2))


def window_errors(log: GameLog, r: int, box2d: bool = True):
    """Per window: (group [W], physim error [W], pybox2d error [W] or None), metres."""
    cfg = world_of(log)
    starts, groups = windows(log, r)
    steps = starts[:, None] + np.arange(r)
    cursor = np.nan_to_num(log.cursor).astype(np.float32)
    n = len(starts)
    sim = np.asarray(_physim_windows(
        cfg, jnp.asarray(log.pos[starts]), jnp.asarray(log.vel[starts]),
        jnp.broadcast_to(jnp.asarray(log.masses), (n, 4)),
        jnp.broadcast_to(jnp.asarray(log.forces), (n, 4, 4)),
        jnp.asarray(log.held[steps], jnp.int32), jnp.asarray(cursor[steps])))
    rec = log.pos[steps + 1]  # [W, R, 4, 2]
    err = np.linalg.norm(sim - rec, axis=-1).max(axis=(1, 2))
    b2 = None
    if box2d:
        from physim.physics.box2d_reference import box2d_rollout
        b2 = np.array([np.linalg.norm(
            box2d_rollout(cfg, log.pos[s], log.vel[s], log.masses, log.forces,
                          log.held[s:s + r], cursor[s:s + r])[0] - log.pos[s + 1:s + r + 1],
            axis=-1).max() for s in starts])
    return groups, err, b2


def summarise(errors: np.ndarray) -> dict:
    """count, share within 1 cm, median, p99 and max of window errors (m)."""
    if errors.size == 0:
        return dict(count=0)
    return dict(count=int(errors.size), within_1cm=float(np.mean(errors <= 0.01)),
                median=float(np.median(errors)), p99=float(np.quantile(errors, 0.99)),
                max=float(errors.max()))


def fidelity(logs, r: int = 10, box2d: bool = True) -> dict:
    """{engine: {group: summary}} over all windows of ``logs``: the groups of :data:`GROUPS`,
    and all_unheld (free, touch and collision). Engines: physim and pybox2d against the
    record, and ``physim_jittered_start``: physim against itself from a start jittered within
    the record's mm rounding (:func:`rounding_errors`)."""
    per = [window_errors(g, r, box2d) for g in logs]
    groups = np.concatenate([p[0] for p in per])
    out = {}
    for engine, k in (("physim", 1), ("pybox2d", 2)):
        if k == 2 and not box2d:
            continue
        e = np.concatenate([p[k] for p in per])
        out[engine] = {g: summarise(e[groups == g]) for g in GROUPS}
        out[engine]["all_unheld"] = summarise(e[groups != "held"])
    rounding = [rounding_errors(g, r) for g in logs]
    e = np.concatenate([x[1] for x in rounding])
    out["physim_jittered_start"] = {g: summarise(e[groups == g]) for g in GROUPS}
    out["physim_jittered_start"]["all_unheld"] = summarise(e[groups != "held"])
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--import-bramley", metavar="FILE.json",
                     help="recordings in the format of Bramley et al. (2018)")
    src.add_argument("--logs", metavar="GAMES.npz", help="physim game logs (save_logs)")
    ap.add_argument("--truth", metavar="FILE.csv", help="truth table for --import-bramley")
    ap.add_argument("--window", type=int, default=10)
    ap.add_argument("--no-box2d", action="store_true", help="physim only")
    ap.add_argument("--out", help="write DIR/replay_fidelity.json")
    args = ap.parse_args(argv)
    if args.window < 1:
        ap.error("--window must be >= 1")
    if args.import_bramley:
        if not args.truth:
            ap.error("--import-bramley needs --truth FILE.csv")
        logs = bramley.read_recordings(args.import_bramley, args.truth)
    else:
        logs = load_logs(args.logs)
    result = fidelity(logs, args.window, box2d=not args.no_box2d)
    for engine, groups in result.items():
        for g, s in groups.items():
            print(json.dumps(dict(engine=engine, group=g, **s)))
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        atomic_write_text(os.path.join(args.out, "replay_fidelity.json"), json.dumps(
            dict(window=args.window, games=len(logs), result=result), indent=1))


if __name__ == "__main__":
    main()
