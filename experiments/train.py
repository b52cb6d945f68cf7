"""Train a Q-learning agent on the active-inference task (docs/spec.md, section 5).

    python -m experiments.train --task {mass,force} --model {mlp,mlp_target,rqn,belief} \\
        --episodes N --seed S --preset {paper,fast,belief} --out DIR [--seeds K] [--resume] \\
        [--n-envs N] [--hypotheses {reference,small:MxF}] [--frames F] [--chunk-episodes C] \\
        [--set FIELD=VALUE ...] [--no-progress] [--checkpoint-every SECONDS] [--devices N] \\
        [--distributed [--coordinator HOST:PORT --num-processes P --process-id I]]
    python -m experiments.train --reward {prediction_error,learning_progress} --out DIR \\
        [--episodes N] [--seed S] [--seeds K] [--resume] [--set FIELD=VALUE ...]

The models: the paper's ``mlp``, ``mlp_target`` and ``rqn`` (on the frames) and ``belief`` (on
frames + belief). The presets: ``paper``, ``fast`` and ``belief``; without ``--preset`` a
``belief`` model trains with ``belief``, the others with ``paper``, and without
``--episodes`` for the preset's budget (1,000 episodes for ``paper`` and ``fast``, 800 for
``belief``). ``--task`` defaults to ``mass``, ``--model`` to ``rqn``, ``--seed`` to 0.

``--reward`` trains a curiosity agent instead (``agents.curiosity``: a Q-network on the
intrinsic reward of its own predictor, the observer off; ``--set`` takes CuriosityConfig
fields; its metrics rows add ``intrinsic`` and ``predictor_loss`` and have no bits).

Writes ``DIR/config.json``, ``DIR/metrics.jsonl`` (one line per training episode: episode,
target_bits, mismatched_bits, steps, loss, epsilon, condition, seed) and ``DIR/checkpoint/``
(orbax: after the first chunk of ``chunk_episodes`` that ends ``--checkpoint-every``
seconds or more after the last save, default 60, 0 = every chunk; after the last chunk; and
on Ctrl-C). ``--seeds K`` trains seeds S..S+K-1 in one
compiled program (vmapped) and writes one run directory per seed, ``DIR/seed_<s>``.
``--resume`` continues each run from its last checkpoint (``--episodes`` may extend it) and
ends with the same metrics as an uninterrupted run (the parallel episodes that finished past
``--episodes`` in the last chunk wait in ``DIR/metrics_pending.jsonl`` for a resume that
extends the run). Without ``--resume`` an existing run in
DIR is an error (nothing is overwritten). Usage errors exit with code 2 and one line.

Devices: the run uses all devices JAX sees, data-parallel (``agents.sharding``): the
parallel-episode axis (``n_envs``), or with ``--seeds K`` the seed axis, is split over the
largest number of devices that divides it (one device: the plain program; ``n_envs = 1``,
the paper preset, runs on one unless ``--seeds`` splits). On a CPU,
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` (set before Python starts) splits the
host into N devices. The metrics equal a one-device run's to float tolerance. ``--devices
N`` uses only the first N devices. The summary line's ``devices`` says how the run was laid
out (devices, sharded axis, where the environment state lives).

Several hosts: ``--distributed`` calls ``jax.distributed.initialize`` first (before any other
JAX call), with ``--coordinator HOST:PORT`` (else ``$JAX_COORDINATOR_ADDRESS``),
``--num-processes`` and ``--process-id`` (left out: auto-detected on SLURM, Open MPI, Cloud
TPU and similar clusters). Start the same command on every host with the same ``--out`` on
a shared filesystem: every process takes part in the program and the checkpoints; process 0
alone writes ``config.json`` and ``metrics.jsonl``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from agents.curiosity import config as curiosity_config, training as curiosity_training
from agents.dqn.config import (PRESETS, TrainConfig, default_episodes, default_preset,
                           make_config, make_env)
from agents.dqn.networks import MODELS
from agents import sharding
from agents.dqn import training
from experiments import runs
from physim.observer import TARGETS


def run_dirs(out: Path, seed: int, n_seeds: int) -> list[Path]:
    """DIR itself for one seed; DIR/seed_<s> for each of several."""
    if n_seeds == 1:
        return [Path(out)]
    return [Path(out) / f"seed_{seed + k}" for k in range(n_seeds)]


def _stack(trees):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


_BOOLS = {"1": True, "true": True, "yes": True, "0": False, "false": False, "no": False}
"""What ``--set FIELD=VALUE`` accepts for a bool field (case-insensitive); anything else is
a usage error (it used to read as False)."""

PENDING = "metrics_pending.jsonl"
"""Beside ``metrics.jsonl``: the episodes that finished past ``--episodes`` in the last chunk
(the parallel episodes still running when the count was reached). They are in the checkpoint's
count but not in ``metrics.jsonl``; a ``--resume`` to a larger ``--episodes`` moves them there,
so that its log equals an uninterrupted run's."""


def _records(rec, k: Optional[int], first_episode: int, episodes: int,
             seed: int) -> tuple[list[dict], list[dict]]:
    """A chunk's records of seed k (None: unvmapped) as metrics rows: (those before
    ``episodes``, those past it)."""
    get = (lambda a: np.asarray(a)) if k is None else (lambda a: np.asarray(a)[k])
    n = int(get(rec.n))
    # a family's own record fields (a curiosity run's intrinsic reward, ...) after the rest
    extra = [f.name for f in dataclasses.fields(rec)
             if f.name not in training.RECORD_FIELDS + ("n",)]
    rows = [dict(episode=first_episode + i, target_bits=float(get(rec.target_bits)[i]),
                 mismatched_bits=float(get(rec.mismatched_bits)[i]),
                 steps=int(get(rec.steps)[i]), loss=float(get(rec.loss)[i]),
                 epsilon=float(get(rec.epsilon)[i]), condition=int(get(rec.condition)[i]),
                 seed=seed, **{name: float(get(getattr(rec, name))[i]) for name in extra})
            for i in range(n)]
    cut = max(0, min(n, episodes - first_episode))
    return rows[:cut], rows[cut:]


def _sync_metrics(run_dir: Path, n_completed: int, episodes: int) -> None:
    """Make ``metrics.jsonl`` hold exactly the first min(n_completed, episodes) episodes of the
    checkpoint: cut what a crash left past it, and take the missing ones from PENDING (the
    overshoot of a run that stopped at a smaller ``--episodes``)."""
    n = min(n_completed, episodes)
    rows = runs.read_jsonl(run_dir / "metrics.jsonl")[:n]
    pending = runs.read_jsonl(run_dir / PENDING)
    while len(rows) < n and pending and pending[0].get("episode") == len(rows):
        rows.append(pending.pop(0))
    runs.atomic_write_text(run_dir / "metrics.jsonl", runs.jsonl_text(rows))
    _write_pending(run_dir, [r for r in pending if r.get("episode", -1) >= len(rows)])


def _write_pending(run_dir: Path, rows: list[dict]) -> None:
    path = run_dir / PENDING
    if rows:
        runs.atomic_write_text(path, runs.jsonl_text(rows))
    elif path.exists():
        path.unlink()


CHECKPOINT_EVERY_S = 60.0
"""Default seconds between checkpoints (``--checkpoint-every``). A checkpoint holds the
replay buffer (up to 100 MB per seed in the ``fast`` preset), and saving one after every
chunk cost about 0.5-1 s per seed and chunk. A crash now costs at most this long plus one
chunk of recomputation; ``--resume`` is exact either way (it restarts from the last
checkpoint and cuts ``metrics.jsonl`` back to it)."""


def train(cfg: TrainConfig, dirs: list[Path], resume: bool = False, progress: bool = True,
          devices=None, checkpoint_every_s: float = CHECKPOINT_EVERY_S):
    """Train seeds cfg.seed .. cfg.seed + len(dirs) - 1 into ``dirs``; returns the carry
    (stacked over seeds when there are several). ``devices``: the devices to split the run
    over (default all, ``jax.devices()``; the rule is :mod:`agents.sharding`'s).

    Checkpoints are saved after the first chunk that ends ``checkpoint_every_s`` seconds or
    more after the last save (0: after every chunk), after the last chunk, and on
    KeyboardInterrupt (the last chunk whose metrics rows were all written)."""
    if not checkpoint_every_s >= 0:
        raise ValueError(f"checkpoint_every_s must be >= 0, got {checkpoint_every_s!r}")
    n_seeds = len(dirs)
    vmapped = n_seeds > 1
    cfgs = [dataclasses.replace(cfg, seed=cfg.seed + k) for k in range(n_seeds)]
    # the compiled loop of the run's family: Q-learning, or a curiosity agent's
    curious = isinstance(cfg, curiosity_config.CuriosityConfig)
    program = curiosity_training if curious else training
    env = (curiosity_config.make_env if curious else make_env)(cfg, "train")
    layout = sharding.training_layout(cfg.n_envs, n_seeds if vmapped else None, devices)
    writer = jax.process_index() == 0  # several processes: one writes config and metrics
    # one seed's carry restored straight into its sharded layout (the seeds layout: whole)
    one_layout = dataclasses.replace(layout, vmapped=False)
    if layout.axis == "seeds":
        one_layout = sharding.Layout(layout.mesh if jax.process_count() > 1 else None)
    carries = []
    mngrs = [runs.checkpoint_manager(d) for d in dirs]
    for c, d, m in zip(cfgs, dirs, mngrs):
        d.mkdir(parents=True, exist_ok=True)
        if writer:
            runs.atomic_write_text(d / "config.json", c.to_json())
        restored = None
        if resume:
            shapes = program.carry_shapes(c, env)
            template = sharding.abstract(shapes, one_layout.carry_shardings(shapes))
            restored = runs.restore_checkpoint(m, template)
        carry = program.init_carry(c, env, jax.random.PRNGKey(c.seed)) if restored is None \
            else restored
        if writer:
            _sync_metrics(d, int(sharding.fetch(carry.n_completed)), cfg.episodes)
        carries.append(carry)
    carry = _stack(carries) if vmapped else carries[0]
    shardings = layout.carry_shardings(carry)
    if shardings is None and jax.process_count() == 1:
        # committed to the default device, as a restored carry and every chunk's output are:
        # a fresh and a resumed run then call the chunk with the same argument placement
        # and share its compiled program (also through the persistent compilation cache)
        shardings = jax.devices()[0] if devices is None else devices[0]
    carry = sharding.put(carry, shardings)
    chunk = program.make_chunk_fn(cfg, env, n_seeds if vmapped else None, layout)

    done = lambda: np.atleast_1d(sharding.fetch(carry.n_completed))
    start = int(done().min())
    bar = tqdm(total=cfg.episodes, initial=min(start, cfg.episodes), unit="ep",
               disable=not progress or not writer, desc=f"{cfg.task}/{cfg.model}/{cfg.preset}")
    if layout.mesh is not None and progress and writer:
        tqdm.write(f"devices: {json.dumps(layout.describe())}")
    c_ep = cfg.chunk_episodes

    def save(carry, counts):
        for k, m in enumerate(mngrs):
            one = jax.tree.map(lambda a: a[k], carry) if vmapped else carry
            runs.save_checkpoint(m, int(counts[k]), one)

    # logged: the last carry whose chunk's metrics rows are all written (what a checkpoint
    # may hold); saved: whether the checkpoints hold it
    last_save, logged, saved = time.monotonic(), carry, True
    try:
        while int(done().min()) < cfg.episodes:
            before = done()
            target = int(min(((before // c_ep) + 1).min() * c_ep, cfg.episodes))
            carry, rec = chunk(carry, np.int32(target))  # numpy: a host value on every process
            after = done()
            tail = []
            for k, (c, d) in enumerate(zip(cfgs, dirs)):
                rows, beyond = _records(rec, k if vmapped else None, int(before[k]),
                                        cfg.episodes, c.seed)
                if writer:
                    runs.append_jsonl(d / "metrics.jsonl", rows)
                    _write_pending(d, beyond)
                tail += rows
            logged, saved = carry, False
            # several processes save together (orbax's save is collective): every chunk, so
            # that no process's clock decides alone
            if (int(after.min()) >= cfg.episodes or jax.process_count() > 1
                    or time.monotonic() - last_save >= checkpoint_every_s):
                save(carry, after)
                last_save, saved = time.monotonic(), True
            bar.update(min(int(after.min()), cfg.episodes) - bar.n)
            if tail:
                what = "intrinsic" if curious else "target_bits"
                bar.set_postfix({what: f"{np.mean([r[what] for r in tail]):.2f}"})
    except KeyboardInterrupt:
        if not saved:
            try:
                save(logged, np.atleast_1d(sharding.fetch(logged.n_completed)))
            except Exception as e:  # e.g. interrupted inside a save: the older one stands
                tqdm.write(f"interrupted: no checkpoint of the last chunk ({e})")
        raise
    finally:
        bar.close()
        for m in mngrs:
            m.close()
    return carry


def parse_args(argv=None):
    ap = argparse.ArgumentParser(
        prog="python -m experiments.train",
        description="Train a Q-learning agent on physim's active-inference task.")
    ap.add_argument("--task", choices=TARGETS, default="mass")
    ap.add_argument("--model", choices=MODELS, default=None, help="default: rqn")
    ap.add_argument("--reward", choices=curiosity_config.REWARDS, default=None,
                    help="train a curiosity agent on this intrinsic reward of its own "
                         "predictor (agents.curiosity) instead of a Q-learner on the "
                         "observer's reward; not with --model / --preset")
    ap.add_argument("--preset", choices=PRESETS, default=None,
                    help="default: 'belief' for --model belief, else 'paper'")
    ap.add_argument("--episodes", type=int, default=None,
                    help="training episodes (default: the preset's, 1000 for paper / fast)")
    ap.add_argument("--seed", type=int, default=None,
                    help="the first seed (default 0; with --resume, the run's own)")
    ap.add_argument("--seeds", type=int, default=1, help="train seeds S..S+K-1 at once")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--resume", action="store_true", help="continue DIR's run(s)")
    ap.add_argument("--n-envs", type=int, default=None, help="parallel episodes (preset's)")
    ap.add_argument("--hypotheses", default=None, help="'reference' or 'small:MxF'")
    ap.add_argument("--frames", type=int, default=None, help="frames per action (40)")
    ap.add_argument("--chunk-episodes", type=int, default=None)
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override any TrainConfig field, e.g. --set gamma=0.9 (repeatable)")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--checkpoint-every", type=float, default=CHECKPOINT_EVERY_S,
                    metavar="SECONDS",
                    help="seconds between checkpoints (default %(default)s; 0: after every "
                         "chunk); the last chunk is always saved")
    ap.add_argument("--devices", type=int, default=None,
                    help="use the first N devices (default: all)")
    dist = ap.add_argument_group("several hosts (jax.distributed)")
    dist.add_argument("--distributed", action="store_true",
                      help="call jax.distributed.initialize before anything else")
    dist.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                      help="process 0's address (default: $JAX_COORDINATOR_ADDRESS or the "
                           "cluster's)")
    dist.add_argument("--num-processes", type=int, default=None)
    dist.add_argument("--process-id", type=int, default=None)
    args = ap.parse_args(argv)
    runs.check_writable(ap, args.out)
    if args.devices is not None and args.devices < 1:
        ap.error("--devices must be >= 1")
    if not args.distributed and (args.coordinator or args.num_processes is not None
                                 or args.process_id is not None):
        ap.error("--coordinator / --num-processes / --process-id need --distributed")
    if args.seeds < 1:
        ap.error("--seeds must be >= 1")
    if not args.checkpoint_every >= 0:
        ap.error("--checkpoint-every must be >= 0")
    if args.episodes is not None and args.episodes < 1:
        ap.error("--episodes must be >= 1")
    return ap, args


def parse_sets(ap, items, cls=TrainConfig) -> dict:
    """``--set FIELD=VALUE`` items -> {field: value} of ``cls``'s fields (TrainConfig, or a
    curiosity run's CuriosityConfig), each value of its field's type (a usage error through
    ``ap`` otherwise; task, model, preset and reward have their own flags)."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or name not in fields or name in ("task", "model", "preset", "reward"):
            ap.error(f"--set {item!r}: expected FIELD=VALUE with FIELD a {cls.__name__} field")
        kind = type(getattr(cls(), name))
        if kind is bool and value.lower() not in _BOOLS:
            ap.error(f"--set {item!r}: {value!r} is not a bool (one of {sorted(set(_BOOLS))})")
        try:
            out[name] = _BOOLS[value.lower()] if kind is bool else kind(value)
        except ValueError:
            ap.error(f"--set {item!r}: {value!r} is not a {kind.__name__}")
    return out


def config_from_args(ap, args) -> tuple[TrainConfig, list[Path]]:
    seed = 0 if args.seed is None else args.seed
    dirs = run_dirs(args.out, seed, args.seeds)
    if args.resume:
        missing = [d for d in dirs if not (d / "config.json").exists()]
        if missing:
            ap.error(f"--resume: no run in {missing[0]} (config.json missing)")
        text = (dirs[0] / "config.json").read_text()
        cfg = (curiosity_config.CuriosityConfig.from_json(text)
               if curiosity_config.is_curiosity_run(dirs[0]) else TrainConfig.from_json(text))
        # the checkpoint's PRNG stream is the run's own seed's: another --seed cannot continue it
        if args.seed is not None and args.seed != cfg.seed:
            ap.error(f"--resume: {dirs[0]} was trained with seed {cfg.seed}, not {args.seed} "
                     "(leave --seed out to continue it)")
        if args.episodes is not None:
            cfg = dataclasses.replace(cfg, episodes=args.episodes)
        return cfg, dirs
    taken = [d for d in dirs if (d / "config.json").exists() or (d / "metrics.jsonl").exists()]
    if taken:
        ap.error(f"{taken[0]} already holds a run: pass --resume or choose another --out")
    if args.reward is not None:
        return _curiosity_config(ap, args, seed), dirs
    if args.model is None:
        args.model = "rqn"
    if args.preset is None:
        args.preset = default_preset(args.model)
    overrides = dict(task=args.task, model=args.model, seed=seed,
                     episodes=default_episodes(args.preset) if args.episodes is None
                     else args.episodes)
    for name, value in (("n_envs", args.n_envs), ("hypotheses", args.hypotheses),
                        ("n_frames", args.frames), ("chunk_episodes", args.chunk_episodes)):
        if value is not None:
            overrides[name] = value
    overrides.update(parse_sets(ap, args.set))
    if "n_envs" in overrides and not make_config(args.preset).replay:
        overrides["batch_size"] = overrides["n_envs"]
    try:
        cfg = make_config(args.preset, **overrides)
    except ValueError as e:
        ap.error(str(e))
    return cfg, dirs


def _curiosity_config(ap, args, seed: int):
    """A new curiosity run's CuriosityConfig from the flags (usage errors through ``ap``)."""
    if args.model is not None or args.preset is not None:
        ap.error("--reward trains a curiosity agent: it takes no --model or --preset")
    over = dict(task=args.task, reward=args.reward, seed=seed)
    for name, value in (("episodes", args.episodes), ("n_envs", args.n_envs),
                        ("hypotheses", args.hypotheses), ("n_frames", args.frames),
                        ("chunk_episodes", args.chunk_episodes)):
        if value is not None:
            over[name] = value
    over.update(parse_sets(ap, args.set, curiosity_config.CuriosityConfig))
    try:
        return curiosity_config.CuriosityConfig(**over)
    except ValueError as e:
        ap.error(str(e))


def main(argv=None):
    ap, args = parse_args(argv)
    if args.distributed:  # first: before any JAX computation
        jax.distributed.initialize(coordinator_address=args.coordinator,
                                   num_processes=args.num_processes,
                                   process_id=args.process_id)
    cfg, dirs = config_from_args(ap, args)
    devices = None
    if args.devices is not None:
        if args.devices > jax.device_count():
            ap.error(f"--devices {args.devices}: only {jax.device_count()} available")
        devices = jax.devices()[:args.devices]
    t0 = time.perf_counter()
    carry = train(cfg, dirs, resume=args.resume, progress=not args.no_progress,
                  devices=devices, checkpoint_every_s=args.checkpoint_every)
    wall = time.perf_counter() - t0
    layout = sharding.training_layout(cfg.n_envs, len(dirs) if len(dirs) > 1 else None,
                                      devices)
    placed = dict(layout.describe(), env_obs=sharding.leaf_layout(carry.env.obs))
    if jax.process_index() != 0:
        return 0
    summary = []
    for d in dirs:
        rows = runs.read_jsonl(d / "metrics.jsonl")
        last = rows[-100:]
        bits = [r["target_bits"] for r in last if r.get("target_bits") is not None]
        summary.append(dict(run=str(d), episodes=len(rows),  # a curiosity run: no bits
                            target_bits_last100=float(np.mean(bits)) if bits else None,
                            steps_last100=float(np.mean([r["steps"] for r in last]))))
    print(json.dumps(dict(task=cfg.task, model=cfg.model, preset=cfg.preset,
                          wall_s=round(wall, 1), runs=summary, devices=placed)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
