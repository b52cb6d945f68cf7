"""Games of any policy as frame logs (:class:`physim.gamelog.GameLog`), by replaying their
controls through the physics.

    python -m experiments.gamelogs DIR [DIR ...] [--task T] [--player NAME] [--check K]

A discrete game is its condition's start state, the passive window (the environment's T
frames, 40 by default, nothing held), then each action's T frames (the puck ``a % 5`` held, the cursor on the action's eased path
from where the last one ended, (0, 0) at the start); a mouse game is the same passive
window, then 10 frames per window (the window's held puck, the cursor moving at the action's
velocity from (0.25, 0.25)). :func:`replay` simulates the true world of G games along those
per-frame controls in one batched, jitted rollout (``physim.physics.stepper.rollout_flat``
with a controlled puck per frame, the physics the observer runs for the observed world), so
the frames are the game's (float rounding aside: the games were simulated in another
program). The logs carry each step's rewards in ``meta["segments"]``: ``first`` (the frame
of each action's or window's first state), ``frames`` (its length), ``target_bits`` and
``mismatched_bits``; also ``meta["kind"]`` ("discrete" or "mouse"), ``meta["done_step"]``,
``meta["solved"]``, ``meta["split"]``. A game that ends while holding a puck ends with
``held[-1]`` = that puck (it was never released).

:func:`discrete_logs` and :func:`mouse_logs` turn the games of ``agents.evaluation.play`` /
``agents.mouse.evaluation.play`` into logs (``experiments.evaluate`` writes them as
``games.npz`` beside ``eval.jsonl``); :func:`logs_from_rows` does the same from an
``eval.jsonl`` (a discrete game's actions are exact there; a mouse game's velocities are
rounded to 4 decimals, so its replay is close to, not exactly, the game played). The command
writes ``DIR/games.npz`` for each DIR holding an ``eval.jsonl`` and a ``config.json``, or
whose games a ``--model`` evaluation wrote (it reads ``DIR/eval.jsonl`` with ``--task``);
``--check K`` also plays the first K discrete games through ``PhysimEnv.step`` again and
prints the largest position and speed difference from the replay (:func:`check_replay`).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import sys
from pathlib import Path
from typing import Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from physim.actions import DEFAULT_FRAMES, N_OBJECTS, action_path, clip_cursor, progress
from physim.gamelog import GameLog, save_logs
from physim.physics.config import WorldConfig
from physim.physics.state import PuckState
from physim.physics.stepper import rollout_flat

GAMES_FILE = "games.npz"
PAD_GAMES = 64
"""Games are replayed in batches padded to a multiple of this, and controls to
:data:`PAD_FRAMES`, so that every evaluation (20 test or 60 training games, discrete or
mouse) runs one compiled replay program."""
PAD_FRAMES = 960
"""24 actions x 40 frames = 96 windows x 10 frames."""


@functools.partial(jax.jit, static_argnums=0)
def _replay(cfg: WorldConfig, world: PuckState, masses, forces, held, cursor):
    _, (p, v) = rollout_flat(cfg, world, masses, forces, held, cursor)
    return jnp.swapaxes(p, 0, 1), jnp.swapaxes(v, 0, 1)


def replay(cfg: WorldConfig, world: PuckState, masses, forces, held, cursor):
    """The true world of G games along per-frame controls, from ``world`` (PuckState [G, 4,
    2], warm-start impulses used if present): masses [G, 4], forces [G, 4, 4], held int [G, T]
    (the puck controlled in step t, 0 none), cursor float [G, T, 2] (NaN where nothing is
    held is fine) -> pos, vel float32 [G, T, 4, 2], the state after each step.

    The games run in blocks of :data:`PAD_GAMES`, padded (at least 2 games: XLA compiles a
    batch of one world differently; at least :data:`PAD_FRAMES` frames), so every evaluation
    shares one compiled program."""
    pos0 = np.asarray(world.pos, np.float32)
    held = np.asarray(held, np.int32)
    cursor = np.nan_to_num(np.asarray(cursor, np.float32))
    if pos0.ndim != 3 or held.ndim != 2 or cursor.shape != held.shape + (2,) \
            or held.shape[0] != pos0.shape[0] or held.shape[0] == 0:
        raise ValueError(f"replay: need world.pos [G, 4, 2], held [G, T], cursor [G, T, 2] with "
                         f"G >= 1; got {pos0.shape}, {held.shape}, {cursor.shape}")
    if held.min(initial=0) < 0 or held.max(initial=0) > 4:
        raise ValueError("replay: held must lie in 0..4")
    g, t = held.shape
    if g > PAD_GAMES:  # blocks of PAD_GAMES: one program for any number of games
        parts = [replay(cfg, jax.tree_util.tree_map(lambda a: a[i:i + PAD_GAMES], world),
                        np.asarray(masses)[i:i + PAD_GAMES], np.asarray(forces)[i:i + PAD_GAMES],
                        held[i:i + PAD_GAMES], cursor[i:i + PAD_GAMES])
                 for i in range(0, g, PAD_GAMES)]
        return tuple(np.concatenate([q[j] for q in parts]) for j in (0, 1))
    rows = max(2, -(-g // PAD_GAMES) * PAD_GAMES)
    cols = max(t, PAD_FRAMES)
    more = lambda a: np.concatenate([a, np.repeat(a[-1:], rows - g, 0)], 0)  # noqa: E731
    world = jax.tree_util.tree_map(lambda a: jnp.asarray(more(np.asarray(a, np.float32))),
                                   world.with_solver_state())
    held = np.pad(more(held), ((0, 0), (0, cols - t)))
    cursor = np.pad(more(cursor), ((0, 0), (0, cols - t), (0, 0)))
    p, v = _replay(cfg, world, jnp.asarray(more(np.asarray(masses, np.float32))),
                   jnp.asarray(more(np.asarray(forces, np.float32))), jnp.asarray(held),
                   jnp.asarray(cursor))
    return np.asarray(p)[:g, :t], np.asarray(v)[:g, :t]


def simulate(cfg: WorldConfig, pos0, vel0, masses, forces, held, cursor):
    """:func:`replay` from fresh start states pos0, vel0 [G, 4, 2], with the start prepended:
    pos, vel float32 [G, T + 1, 4, 2] (frame 0 the start), for synthetic games."""
    pos0 = np.asarray(pos0, np.float32)
    vel0 = np.asarray(vel0, np.float32)
    p, v = replay(cfg, PuckState(pos=jnp.asarray(pos0), vel=jnp.asarray(vel0)), masses, forces,
                  held, cursor)
    return np.concatenate([pos0[:, None], p], 1), np.concatenate([vel0[:, None], v], 1)


def _passive(env, index):
    """Frames 0..40 of games at conditions ``index`` (the start state, then the passive window
    as the environment's reset table holds it) and the world after it (with impulses)."""
    base = getattr(env, "discrete", env)  # a MouseEnv's reset is its discrete task's
    state = jax.vmap(base.reset_to)(jnp.asarray(index, jnp.int32))
    obs = np.asarray(state.info["observation"], np.float64)             # [G, 40, 4, 4]
    world = jax.tree_util.tree_map(np.asarray, state.pipeline_state.world)
    speed, phi = obs[..., 0], obs[..., 1]
    pos = obs[..., 2:4]
    vel = np.stack([speed * np.cos(phi), speed * np.sin(phi)], -1)
    c = env.conditions
    pos = np.concatenate([np.asarray(c.pos)[index][:, None], pos], 1).astype(np.float32)
    vel = np.concatenate([np.asarray(c.vel)[index][:, None], vel], 1).astype(np.float32)
    return pos, vel, world


def discrete_controls(actions, n_frames: int = DEFAULT_FRAMES):
    """actions int [G, S] -> held int32 [G, S * T], cursor float32 [G, S * T, 2]: each
    action's puck and eased path, chained from the cursor (0, 0) (docs/spec.md, section 3)."""
    actions = np.asarray(actions, np.int32)
    p = progress(n_frames)

    def one(cursor, a):
        path = action_path(a, cursor, p)
        return path[-1], path

    def game(acts):
        _, paths = jax.lax.scan(one, jnp.zeros(2, jnp.float32), acts)
        return paths.reshape(-1, 2)

    cursor = np.asarray(jax.jit(jax.vmap(game))(jnp.asarray(actions)))
    held = np.repeat(actions % N_OBJECTS, n_frames, axis=1).astype(np.int32)
    return held, cursor


def mouse_controls(actions, held, window: int = 10):
    """actions float [G, S, 3] (cleaned, as played), held int [G, S] -> held int32
    [G, S * window], cursor float32 [G, S * window, 2] (physim.mouse.window_path, chained
    from (0.25, 0.25))."""
    from physim.mouse import MAX_CURSOR_SPEED, window_path

    actions = np.asarray(actions, np.float32)

    def one(cursor, a):
        path = window_path(cursor, a[:2] * jnp.float32(MAX_CURSOR_SPEED), window)
        return path[-1], path

    def game(acts):
        _, paths = jax.lax.scan(one, clip_cursor(jnp.zeros(2)), acts)
        return paths.reshape(-1, 2)

    cursor = np.asarray(jax.jit(jax.vmap(game))(jnp.asarray(actions)))
    return np.repeat(np.asarray(held, np.int32), window, axis=1), cursor


def _logs(env, index, held, cursor, button, seg_frames, done_step, target_bits,
          mismatched_bits, player, kind, meta, solved=None, preset="paper"):
    """GameLogs of G games from per-step controls (see the module docstring)."""
    index = np.asarray(index, np.int64)
    g = len(index)
    cfg_world = env.cfg_world
    conditions = env.conditions
    passive = getattr(env, "discrete", env).cfg_obs.n_frames  # the reset's passive window
    pre = np.zeros((g, passive), np.int32)
    held_f = np.concatenate([pre, held], 1)
    cursor_f = np.concatenate([np.full((g, passive, 2), np.nan, np.float32), cursor], 1)
    button_f = np.concatenate([np.zeros((g, passive), bool), button], 1)
    masses = np.asarray(conditions.masses)[index]
    forces = np.asarray(conditions.forces)[index]
    pos0, vel0, world = _passive(env, index)
    pos, vel = replay(cfg_world, world, masses, forces, held, cursor)
    pos, vel = np.concatenate([pos0, pos], 1), np.concatenate([vel0, vel], 1)
    # one more control column: the last state's (no step follows it)
    held_f, cursor_f, button_f = (np.concatenate([a, a[:, -1:]], 1)
                                  for a in (held_f, cursor_f, button_f))
    logs = []
    for i in range(g):  # host-side packing of each game's rows
        steps = int(done_step[i])
        t = passive + steps * seg_frames + 1
        h = held_f[i, :t].copy()
        c = cursor_f[i, :t].copy()
        b = button_f[i, :t].copy()
        h[-1] = h[-2] if steps else 0  # the game ends: nothing releases what it holds
        b[-1] = b[-2] if steps else False
        c[-1] = c[-2]
        first = [passive + 1 + j * seg_frames for j in range(steps)]
        info = dict(meta, kind=kind, done_step=steps,
                    segments=dict(first=first, frames=seg_frames,
                                  target_bits=[float(x) for x in target_bits[i][:steps]],
                                  mismatched_bits=[float(x) for x in mismatched_bits[i][:steps]]))
        if solved is not None:
            info["solved"] = bool(solved[i])
        logs.append(GameLog(pos=pos[i, :t], vel=vel[i, :t], cursor=c, held=h, button=b,
                            time_ms=np.arange(t) * (1000.0 * cfg_world.dt), masses=masses[i],
                            forces=forces[i], task=env.target, world=preset,
                            condition=int(index[i]), player=player, meta=info))
    return logs


def discrete_logs(env, games: dict, conditions, player: str, meta: Optional[dict] = None,
                  world: str = "paper"):
    """GameLogs of discrete games: ``env`` a PhysimEnv, ``games`` the arrays of
    ``agents.evaluation.play`` (actions [G, S], target_bits, mismatched_bits, done_step,
    solved), ``conditions`` int [G] its condition indices, ``world`` the preset's name that
    the logs carry ("bramley2018" for ``physim.bramley.make_env``'s environments)."""
    n_frames = env.cfg_obs.n_frames
    held, cursor = discrete_controls(games["actions"], n_frames)
    return _logs(env, conditions, held, cursor, held > 0, n_frames, games["done_step"],
                 games["target_bits"], games["mismatched_bits"], player, "discrete",
                 dict(meta or {}), games.get("solved"), world)


def mouse_logs(env, games: dict, conditions, player: str, meta: Optional[dict] = None,
               world: str = "paper"):
    """GameLogs of mouse games: ``env`` a MouseEnv, ``games`` the arrays of
    ``agents.mouse.evaluation.play`` (actions [G, S, 3], held [G, S], ...); ``world`` as
    :func:`discrete_logs`."""
    from physim.mouse import WINDOW_FRAMES

    held, cursor = mouse_controls(games["actions"], games["held"], WINDOW_FRAMES)
    button = np.repeat(np.asarray(games["actions"])[..., 2] > 0, WINDOW_FRAMES, axis=1)
    return _logs(env, conditions, held, cursor, button, WINDOW_FRAMES, games["done_step"],
                 games["target_bits"], games["mismatched_bits"], player, "mouse",
                 dict(meta or {}), games.get("solved"), world)


def regrain(logs, window: int = 10, cfg: WorldConfig = WorldConfig()) -> tuple[list, list]:
    """Two replays of games ``logs`` from their start states (frame 0, fresh), with their own
    held pucks: (as logged: the cursor frame by frame; at the mouse task's grain: in each
    ``window``-frame window, counted from frame 0, the cursor moves at a constant velocity
    (``physim.mouse.window_path``) to where the logged cursor is at the window's end). A
    discrete action grabs its puck wherever the cursor is, which MouseEnv's button does not,
    so the held pucks are kept as logged. NaN cursor points (nothing held) count as (0, 0),
    the discrete task's start cursor. ``cfg``: the physics (physim's world by default). The
    logs' other fields are kept."""
    from physim.mouse import window_path

    logs = list(logs)
    if not logs:
        raise ValueError("regrain: no games")
    n = np.array([g.n_frames - 1 for g in logs])                    # steps per game
    t = int(-(-n.max() // window) * window)
    g_count = len(logs)
    held = np.zeros((g_count, t), np.int32)
    cursor = np.zeros((g_count, t, 2), np.float32)
    for i, g in enumerate(logs):  # host-side packing of each game's rows
        held[i, :n[i]] = g.held[:n[i]]
        cursor[i, :n[i]] = np.nan_to_num(g.cursor[:n[i]])
        cursor[i, n[i]:] = cursor[i, n[i] - 1] if n[i] else 0.0
    ends = cursor.reshape(g_count, t // window, window, 2)[:, :, -1]
    prev = np.concatenate([np.zeros((g_count, 1, 2), np.float32), ends[:, :-1]], 1)
    coarse = np.asarray(window_path(jnp.asarray(prev), jnp.asarray((ends - prev) / window),
                                    window)).reshape(g_count, t, 2)
    pos0 = np.stack([g.pos[0] for g in logs])
    vel0 = np.stack([g.vel[0] for g in logs])
    masses = np.stack([g.masses for g in logs])
    forces = np.stack([g.forces for g in logs])
    out = []
    for path in (cursor, coarse):
        pos, vel = simulate(cfg, pos0, vel0, masses, forces, held, path)
        full = np.concatenate([path, path[:, -1:]], 1)
        out.append([dataclasses.replace(
            g, pos=pos[i, :g.n_frames], vel=vel[i, :g.n_frames],
            cursor=np.where(np.isnan(g.cursor), np.nan, full[i, :g.n_frames]))
            for i, g in enumerate(logs)])
    return out[0], out[1]


def games_from_rows(rows: Sequence[dict], mouse: bool) -> tuple[dict, np.ndarray]:
    """The ``play`` arrays (padded) and condition indices of ``eval.jsonl`` rows."""
    if not rows:
        raise ValueError("no games in the rows")
    steps = max(1, max(int(r["done_step"]) for r in rows))
    g = len(rows)
    out = dict(done_step=np.array([int(r["done_step"]) for r in rows]),
               solved=np.array([bool(r.get("solved", False)) for r in rows]),
               target_bits=np.zeros((g, steps), np.float32),
               mismatched_bits=np.zeros((g, steps), np.float32))
    if mouse:
        out["actions"] = np.zeros((g, steps, 3), np.float32)
        out["held"] = np.zeros((g, steps), np.int32)
    else:
        out["actions"] = np.zeros((g, steps), np.int32)
    for i, r in enumerate(rows):
        k = int(r["done_step"])
        if k:
            out["actions"][i, :k] = np.asarray(r["actions"])
            out["target_bits"][i, :k] = r["target_bits"]
            out["mismatched_bits"][i, :k] = r["mismatched_bits"]
            if mouse:
                out["held"][i, :k] = r["held"]
    return out, np.array([int(r["condition"]) for r in rows])


def policy_name(run_dir: Path) -> str:
    """What a run directory played, from its config.json (or its folder name)."""
    search = run_dir.name == "search"
    cfg_path = (run_dir.parent if search else run_dir) / "config.json"
    if cfg_path.exists():
        cfg = json.loads(cfg_path.read_text())
        if cfg.get("kind") == "mouse_ppo":
            return "mouse_ppo"
        model = cfg.get("model", "")
        return f"{model}+search" if search else model
    return run_dir.name


def write_games(path: Path, logs) -> None:
    """``path`` (a games.npz) written atomically."""
    save_logs(path, logs)


def check_replay(env, rows, logs, n_games: int = 2) -> dict:
    """The first ``n_games`` discrete games of ``rows`` (eval.jsonl) played again through
    ``env.step`` action by action: the largest difference of the pucks' positions (m) and
    speeds (m/s) between the environment's observations and the replayed ``logs``."""
    step = jax.jit(env.step)
    err_pos, err_speed = 0.0, 0.0
    for row, log in list(zip(rows, logs))[:n_games]:
        state = env.reset_to(int(row["condition"]))
        obs = [np.asarray(state.info["observation"])]
        for a in row["actions"]:
            state = step(state, int(a))
            obs.append(np.asarray(state.info["observation"]))
        obs = np.concatenate(obs)                                         # [T, 4, 4]
        err_pos = max(err_pos, float(np.abs(obs[..., 2:4] - log.pos[1:]).max()))
        err_speed = max(err_speed, float(np.abs(obs[..., 0] - np.linalg.norm(log.vel[1:],
                                                                              axis=-1)).max()))
    return dict(games=min(n_games, len(rows)), max_position_error_m=err_pos,
                max_speed_error_m_s=err_speed)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.gamelogs",
                                 description="Write DIR/games.npz from DIR/eval.jsonl by "
                                             "replaying its games' controls.")
    ap.add_argument("dirs", type=Path, nargs="+", help="folders holding an eval.jsonl")
    ap.add_argument("--task", choices=("mass", "force"),
                    help="the task, where DIR has no config.json (a --model evaluation)")
    ap.add_argument("--player", help="the player's name (default: the run's model)")
    ap.add_argument("--mouse", action="store_true",
                    help="the games are mouse games (default: read from config.json or rows)")
    ap.add_argument("--split", choices=("train", "test"), default="test")
    ap.add_argument("--check", type=int, metavar="K", default=0,
                    help="also play the first K discrete games through the environment and "
                         "print the largest difference from the replay")
    args = ap.parse_args(argv)
    if args.check < 0:
        ap.error("--check K needs K >= 0")
    from experiments import runs

    for d in args.dirs:
        if not (d / "eval.jsonl").exists():
            ap.error(f"{d}: no eval.jsonl")
    runs.check_writable(ap, *args.dirs)
    for d in args.dirs:
        rows = [json.loads(line) for line in (d / "eval.jsonl").read_text().splitlines() if line]
        cfg_dir = d.parent if d.name == "search" else d
        task = args.task
        if (cfg_dir / "config.json").exists():
            task = json.loads((cfg_dir / "config.json").read_text()).get("task", task)
        if task is None:
            ap.error(f"{d}: no config.json; give --task")
        mouse = args.mouse or (bool(rows) and "held" in rows[0])
        games, conds = games_from_rows(rows, mouse)
        player = args.player or policy_name(d)
        seed_dir = cfg_dir.name
        meta = dict(source=str(d), split=args.split)
        if seed_dir.startswith("seed_") and seed_dir[5:].isdigit():
            meta["seed"] = int(seed_dir[5:])
        if mouse:
            from physim.mouse import MouseEnv
            env = MouseEnv(task, split=args.split)
            logs = mouse_logs(env, games, conds, player, meta)
        else:
            from physim.env import PhysimEnv
            env = PhysimEnv(task, split=args.split)
            logs = discrete_logs(env, games, conds, player, meta)
        write_games(d / GAMES_FILE, logs)
        line = dict(dir=str(d), player=player, task=task, games=len(logs),
                    frames=int(sum(g.n_frames for g in logs)))
        if args.check and not mouse:
            line["check"] = check_replay(env, rows, logs, args.check)
        print(json.dumps(line))
    return 0


if __name__ == "__main__":
    sys.exit(main())
