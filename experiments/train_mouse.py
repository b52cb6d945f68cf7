"""Train brax's PPO on the free-mouse task (docs/mouse.md).

    python -m experiments.train_mouse --task {mass,force} [--episodes N | --timesteps W] \\
        --seed S --out DIR [--hypotheses small:MxF] [--set FIELD=VALUE ...] [--no-progress]

Runs ``brax.training.agents.ppo.train.train``, imported and unchanged, on
``physim_<task>_mouse`` (:class:`physim.mouse.MouseEnv`, the train split) with the settings
of :class:`agents.mouse.ppo.MousePPOConfig`. ``--episodes N`` trains on N x 96 windows (the
windows of N full-length games; games that end sooner leave room for more of them);
``--timesteps W`` on W windows; neither: the default budget (1,572,864 windows on
``small:8x8``, 16,384 full-length games), the one measured in docs/mouse.md. brax rounds the budget up to whole
updates per epoch.

Writes ``DIR/config.json`` (the MousePPOConfig, first), ``DIR/metrics.jsonl`` (one line per
progress callback of brax: ``kind`` "episode" after every update, with the mean return,
length, target bits and windows holding a puck of the last finished games; ``kind``
"training" after every epoch, with brax's losses and steps per second; every line with
``step`` (windows so far) and ``wall_s``), and ``DIR/checkpoint/<step>/``, brax's own PPO
checkpoint (normaliser, policy and value parameters, ``ppo_network_config.json``) after
every epoch. A tqdm bar follows brax's step count. An existing run in DIR is an error.
Prints one JSON line: task, wall_s (the whole command, compile included), steps, the last
episode metrics. Usage errors exit with code 2 and one line.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from tqdm import tqdm

from agents.mouse.ppo import MousePPOConfig, make_env, network_factory, ppo_kwargs
from experiments import runs
from physim.mouse import ACTION_SIZE, MAX_WINDOWS
from physim.observer import TARGETS

from physim._brax import brax  # noqa: F401  (brax, without mujoco's import-time print)
from brax.training.agents.ppo import train as ppo_train


def _floats(metrics: dict) -> dict:
    out = {}
    for k, v in metrics.items():
        try:
            out[k] = runs.json_safe(float(v))
        except (TypeError, ValueError):
            continue
    return out


def train(cfg: MousePPOConfig, out: Path, progress: bool = True):
    """Train one run into ``out``; returns brax's (make_policy, params, metrics)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs.atomic_write_text(out / "config.json", cfg.to_json())
    env = make_env(cfg, "train")
    t0 = time.perf_counter()
    bar = tqdm(total=cfg.num_timesteps, unit="win", disable=not progress,
               desc=f"{cfg.task}/mouse-ppo")

    def progress_fn(step, metrics):
        kind = "episode" if any(k.startswith("episode/") for k in metrics) else "training"
        row = dict(kind=kind, step=int(step), wall_s=round(time.perf_counter() - t0, 2),
                   **_floats(metrics))
        runs.append_jsonl(out / "metrics.jsonl", [row])
        if kind == "episode":
            bar.update(max(0, min(int(step), cfg.num_timesteps) - bar.n))
            if "episode/sum_reward" in metrics:
                bar.set_postfix(bits=f"{float(metrics['episode/sum_reward']):.2f}",
                                windows=f"{float(metrics.get('episode/length', 0)):.0f}")

    result = ppo_train.train(environment=env, progress_fn=progress_fn,
                             save_checkpoint_path=str((out / "checkpoint").absolute()),
                             **ppo_kwargs(cfg))
    bar.close()
    return result


def parse_args(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.train_mouse",
                                 description="Train brax's PPO on physim's free-mouse task.")
    ap.add_argument("--task", choices=TARGETS, default="mass")
    budget = ap.add_mutually_exclusive_group()
    budget.add_argument("--episodes", type=int, default=None,
                        help=f"train on N x {MAX_WINDOWS} windows (default: the measured budget)")
    budget.add_argument("--timesteps", type=int, default=None, help="train on W windows")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--hypotheses", default=None, help="'reference' or 'small:MxF' (default: MousePPOConfig's, small:8x8)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a MousePPOConfig field, e.g. --set num_envs=16 (repeatable)")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    runs.check_writable(ap, args.out)
    for name in ("episodes", "timesteps"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            ap.error(f"--{name} must be >= 1")
    if (args.out / "config.json").exists() or (args.out / "metrics.jsonl").exists():
        ap.error(f"{args.out} already holds a run: choose another --out")
    return ap, args


def config_from_args(ap, args) -> MousePPOConfig:
    overrides = dict(task=args.task, seed=args.seed)
    if args.episodes is not None:
        overrides["num_timesteps"] = args.episodes * MAX_WINDOWS
    if args.timesteps is not None:
        overrides["num_timesteps"] = args.timesteps
    if args.hypotheses is not None:
        overrides["hypotheses"] = args.hypotheses
    fields = {f.name: f for f in dataclasses.fields(MousePPOConfig)}
    default = MousePPOConfig()
    for item in args.set:
        name, sep, value = item.partition("=")
        if not sep or name not in fields or name in ("task", "seed", "kind"):
            ap.error(f"--set {item!r}: expected FIELD=VALUE with FIELD a MousePPOConfig field")
        kind = type(getattr(default, name))
        try:
            if kind is bool:
                overrides[name] = value.lower() in ("1", "true", "yes")
            elif kind is tuple:
                overrides[name] = tuple(int(x) for x in value.split(",") if x)
            else:
                overrides[name] = kind(value)
        except ValueError:
            ap.error(f"--set {item!r}: {value!r} is not a {kind.__name__}")
    try:
        cfg = MousePPOConfig(**overrides)
        # the networks are built once here (host-side, nothing traced), so that a setting
        # they refuse fails before --out is written, not inside brax's train
        network_factory(cfg)(make_env(cfg, "train").observation_size, ACTION_SIZE)
        return cfg
    except ValueError as e:
        ap.error(str(e))


def main(argv=None):
    ap, args = parse_args(argv)
    cfg = config_from_args(ap, args)
    t0 = time.perf_counter()
    train(cfg, args.out, progress=not args.no_progress)
    wall = time.perf_counter() - t0
    rows = runs.read_jsonl(args.out / "metrics.jsonl")
    last = next((r for r in reversed(rows) if r["kind"] == "episode"), {})
    print(json.dumps(dict(task=cfg.task, run=str(args.out), wall_s=round(wall, 1),
                          steps=last.get("step"),
                          episode={k[len("episode/"):]: v for k, v in last.items()
                                   if k.startswith("episode/")})))
    return 0


if __name__ == "__main__":
    sys.exit(main())
