"""Data-parallel training (agents.sharding) on two forced host devices.

Children run ``python -m experiments.train`` with ``XLA_FLAGS=--xla_force_host_platform_
device_count=2`` (the flag must be set before JAX starts, so in a fresh process); the
one-device reference runs in this process with ``--devices 1`` while the child works (the
machine is shared: the two programs compile side by side). Tiny settings: 4 x 4 hypotheses,
10 frames per action, chunks of 2 episodes, E = 2 parallel episodes.
"""

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from agents import sharding
from experiments import train
from experiments.runs import read_jsonl

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--model", "rqn", "--hypotheses", "small:4x4", "--frames", "10", "--chunk-episodes", "2",
        "--no-progress"]
# the fast preset (replay, minibatch updates) at E = 2; a small batch so that learning starts
# within the first episodes
FAST = TINY + ["--preset", "fast", "--set", "n_envs=2", "--set", "batch_size=8",
               "--set", "replay_capacity=256"]
EXACT = ("episode", "steps", "epsilon", "condition", "seed")
FLOATS = ("target_bits", "mismatched_bits", "loss")


def _child_env(tmp_path, n_devices=2):
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") +
                        f" --xla_force_host_platform_device_count={n_devices}").strip()
    # a resumed child loads the first child's compiled program instead of compiling again
    env["JAX_COMPILATION_CACHE_DIR"] = str(tmp_path / "jax_cache")
    return env


def _cli(args, env, timeout=1500):
    # timeout: a hang guard (a child takes 60-90 s here, once over 600 s on the loaded machine)
    p = subprocess.run([sys.executable, "-m", "experiments.train", *args], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def _in_background(fn):
    """Run fn() in a thread; returns join() -> fn's result (re-raising its error)."""
    box = {}

    def run():
        try:
            box["out"] = fn()
        except BaseException as e:  # noqa: BLE001 - re-raised in join
            box["err"] = e

    t = threading.Thread(target=run)
    t.start()

    def join():
        t.join()
        if "err" in box:
            raise box["err"]
        return box["out"]
    return join


def _assert_same_metrics(a: Path, b: Path, n: int):
    ra, rb = read_jsonl(a / "metrics.jsonl"), read_jsonl(b / "metrics.jsonl")
    assert len(ra) == len(rb) == n
    for x, y in zip(ra, rb):
        assert {k: x[k] for k in EXACT} == {k: y[k] for k in EXACT}
        for k in FLOATS:
            assert (x[k] is None) == (y[k] is None), (k, x, y)
            if x[k] is not None:
                assert x[k] == pytest.approx(y[k], rel=1e-5, abs=1e-6), (k, x, y)


def test_largest_divisor_rule():
    cases = {(1, 2): 1, (2, 2): 2, (3, 2): 1, (8, 2): 2, (8, 3): 2, (12, 8): 6, (7, 8): 7,
             (5, 1): 1}
    assert {k: sharding.largest_divisor(*k) for k in cases} == cases
    one = sharding.training_layout(8, devices=[sharding.jax.devices()[0]])
    assert one.mesh is None and one.axis is None and one.n_devices == 1


def test_layout_rule_on_two_devices(tmp_path):
    script = r"""
import json
from agents.sharding import training_layout
cases = [(1, None), (2, None), (3, None), (8, None), (1, 2), (1, 3), (2, 3), (2, 2), (3, 4)]
print(json.dumps([[e, s, training_layout(e, s).axis, training_layout(e, s).n_devices]
                  for e, s in cases]))
"""
    p = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=_child_env(tmp_path),
                       capture_output=True, text=True, timeout=120, check=True)
    got = {(e, s): (axis, d) for e, s, axis, d in json.loads(p.stdout.strip().splitlines()[-1])}
    assert got == {(1, None): (None, 1), (2, None): ("envs", 2), (3, None): (None, 1),
                   (8, None): ("envs", 2), (1, 2): ("seeds", 2), (1, 3): (None, 1),
                   (2, 3): ("envs", 2), (2, 2): ("seeds", 2), (3, 4): ("seeds", 2)}


@pytest.mark.slow  # about 3 min of compiling, 3 children; test_parallel covers 2 devices quickly
def test_cli_two_devices_shard_envs_and_match_one_device(tmp_path):
    """The CLI on two devices splits the E axis (the carry's env leaves live half on each
    device), resumes from a sharded checkpoint, and writes the one-device run's metrics."""
    two = tmp_path / "two"
    env = _child_env(tmp_path)

    def sharded_run():
        first = _cli(FAST + ["--episodes", "2", "--out", str(two)], env)
        # the crash case: an extra metrics line after the last checkpoint is cut on resume
        with open(two / "metrics.jsonl", "a") as f:
            f.write(json.dumps({"episode": 2, "target_bits": -1.0}) + "\n")
        second = _cli(["--resume", "--episodes", "4", "--out", str(two), "--no-progress"], env)
        return first, second

    join = _in_background(sharded_run)
    one = tmp_path / "one"
    assert train.main(FAST + ["--episodes", "4", "--devices", "1", "--out", str(one)]) == 0
    first, second = join()
    for out in (first, second):
        placed = out["devices"]
        assert placed["devices"] == 2 and placed["axis"] == "envs"
        obs = placed["env_obs"]
        assert obs["type"] == "NamedSharding" and obs["n_devices"] == 2
        assert obs["spec"].endswith("('worlds',)")  # P('worlds'): the first axis split
        assert obs["shard_shape"] == [1] + obs["shape"][1:] and obs["shape"][0] == 2
    _assert_same_metrics(two, one, 4)
    # learning took place (the minibatch path ran, split over the devices)
    assert any(r["loss"] is not None for r in read_jsonl(two / "metrics.jsonl"))
    # a checkpoint saved on two devices resumes on one (this process's compiled program)
    for d in (two, one):
        assert train.main(["--resume", "--episodes", "6", "--devices", "1", "--out", str(d),
                           "--no-progress"]) == 0
    _assert_same_metrics(two, one, 6)


@pytest.mark.slow
@pytest.mark.parametrize("extra,axis,shard", [
    (["--seeds", "2"], "seeds", [1, 1]),                  # the seed axis split, E = 1
    (["--seeds", "3", "--n-envs", "2"], "envs", [3, 1]),  # 3 seeds do not split: E does
])
def test_cli_vmapped_seeds_two_devices_match_one(tmp_path, extra, axis, shard):
    args = TINY + ["--episodes", "4", "--seed", "5", *extra]
    join = _in_background(lambda: _cli(args + ["--out", str(tmp_path / "two")],
                                       _child_env(tmp_path)))
    assert train.main(args + ["--devices", "1", "--out", str(tmp_path / "one")]) == 0
    placed = join()["devices"]
    assert placed["devices"] == 2 and placed["axis"] == axis
    assert placed["env_obs"]["shard_shape"][:2] == shard
    seeds = range(5, 5 + int(extra[1]))
    for s in seeds:
        _assert_same_metrics(tmp_path / "two" / f"seed_{s}", tmp_path / "one" / f"seed_{s}", 4)


PLANNER_SCRIPT = r"""
import json, jax, jax.numpy as jnp, numpy as np
from agents.planning import planner as P
from agents import sharding
from agents.dqn.config import make_config, make_env
from agents.evaluation import play
env = make_env(make_config("paper", hypotheses="small:4x4", n_frames=10), "test")
one = P.eig_policy(env, top_k=2, n_candidates=4, devices=jax.devices()[:1])
two = P.eig_policy(env, top_k=2, n_candidates=4)
out = {}
for name, pol in (("one", one), ("two", two)):
    g = play(env, pol, jax.random.PRNGKey(0), np.arange(3))
    out[name] = {k: np.asarray(v).tolist() for k, v in g.items()}
out["mesh"] = int(sharding.planner_mesh(4).devices.size)
print(json.dumps(out))
"""


@pytest.mark.slow
def test_planner_candidates_split_over_two_devices(tmp_path):
    p = subprocess.run([sys.executable, "-c", PLANNER_SCRIPT], cwd=ROOT,
                       env=_child_env(tmp_path), capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["mesh"] == 2
    one, two = out["one"], out["two"]
    assert one["actions"] == two["actions"] and one["done_step"] == two["done_step"]
    for k in ("target_bits", "mismatched_bits"):
        np.testing.assert_allclose(np.asarray(one[k]), np.asarray(two[k]), rtol=1e-5,
                                   atol=1e-6)
