"""World-steps per second of physim vs pybox2d on the inference workload, in one process.

The workload: E episodes, each one observed start state (a reference training condition) and
one random action (a controlled puck and its 40-frame cursor path), simulated under all 1,024
reference hypotheses. A world-step is one frame of one world. pybox2d runs the same scenes
with the same force and control semantics (``physim.physics.box2d_reference``), one world at a time:
"fresh" builds a new world per rollout, as the paper's code did; "bare" only steps one world.

    python -m experiments.benchmark [--episodes 1 8 32] [--repeats 5] [--box2d-rollouts 200]
                                    [--host-devices 2]

physim runs data-parallel over all local devices (``physim.physics.parallel``). On a CPU, JAX sees
one device unless XLA is told to split the host: the benchmark measures that setting too,
in a child process started with ``XLA_FLAGS=--xla_force_host_platform_device_count=N``.
It also times the environment (``physim.env``): one step's latency at E = 1 and the
throughput of a vmapped step at E = 32, in episode-steps per second.
Prints one JSON line: rates (medians over repeats) and ratios against pybox2d.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import physim
from physim.physics.box2d_reference import Box2DWorld, box2d_rollout
from physim.conditions import draw_reference
from physim.scenes import _paths
from physim.physics.state import PuckState
from physim.physics.parallel import rollout_sharded

T = 40


def workload(n_episodes: int, seed: int = 0):
    """Flat inputs for E episodes x 1,024 hypotheses: ([E*H] PuckState, masses, forces, obj,
    path) and the per-episode scene for pybox2d."""
    space, train, _ = draw_reference()
    h = space.size
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(train.mass_index), n_episodes)
    obj, path = _paths(rng, n_episodes, T)
    pos = np.repeat(train.pos[idx], h, 0)
    vel = np.repeat(train.vel[idx], h, 0)
    masses = np.tile(space.flat_masses(), (n_episodes, 1))
    forces = np.tile(space.flat_forces(), (n_episodes, 1, 1))
    flat = (PuckState(pos=jnp.asarray(pos, jnp.float32), vel=jnp.asarray(vel, jnp.float32)),
            jnp.asarray(masses), jnp.asarray(forces), jnp.asarray(np.repeat(obj, h), jnp.int32),
            jnp.asarray(np.repeat(path, h, 0), jnp.float32))
    scenes = [(train.pos[i], train.vel[i], o, p) for i, o, p in zip(idx, obj, path)]
    return flat, scenes, space


def time_physim(cfg, n_episodes: int, repeats: int):
    flat, _, _ = workload(n_episodes)
    fn = lambda *a: rollout_sharded(cfg, *a)[0]  # noqa: E731
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*flat))
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*flat))
        times.append(time.perf_counter() - t0)
    steps = flat[1].shape[0] * T
    return steps / statistics.median(times), compile_s


def time_env(repeats: int, n_batch: int = 32):
    """The environment (reference space, test split): one jitted step's latency at E = 1 and
    the throughput of a jitted vmapped step at E = n_batch, in episode-steps per second."""
    from physim.env import PhysimEnv

    env = PhysimEnv(target="mass", split="test")
    rng = np.random.default_rng(0)
    step = jax.jit(env.step)
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    jax.block_until_ready(step(state, jnp.int32(7)))
    lat = []
    for _ in range(repeats):
        a = jnp.int32(rng.integers(env.action_size))
        t0 = time.perf_counter()
        jax.block_until_ready(step(state, a))
        lat.append(time.perf_counter() - t0)
    vstep = jax.jit(jax.vmap(env.step))
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), n_batch))
    acts = jnp.asarray(rng.integers(env.action_size, size=n_batch), jnp.int32)
    jax.block_until_ready(vstep(states, acts))
    thr = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(vstep(states, acts))
        thr.append(time.perf_counter() - t0)
    return statistics.median(lat), n_batch / statistics.median(thr)


def time_box2d(cfg, n_rollouts: int):
    _, scenes, space = workload(8)
    masses, forces = space.flat_masses(), space.flat_forces()
    rng = np.random.default_rng(1)
    times = []
    for r in range(n_rollouts):
        pos, vel, obj, path = scenes[r % len(scenes)]
        hyp = rng.integers(space.size)
        t0 = time.perf_counter()
        box2d_rollout(cfg, pos, vel, masses[hyp], forces[hyp], obj, path)
        times.append(time.perf_counter() - t0)
    fresh = T / statistics.median(times)
    pos, vel, obj, path = scenes[0]
    world = Box2DWorld(cfg, pos, vel, masses[0], forces[0])
    bare = []
    for _ in range(max(5, n_rollouts // 20)):
        t0 = time.perf_counter()
        for c in path:
            world.step(int(obj), c)
        bare.append(time.perf_counter() - t0)
    return fresh, T / statistics.median(bare)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, nargs="+", default=[1, 8, 32])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--box2d-rollouts", type=int, default=200)
    ap.add_argument("--host-devices", type=int, default=2,
                    help="also measure physim on this many forced host devices (0: skip)")
    ap.add_argument("--physim-only", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    # compile times and first-call rates are measured: no program comes from the cache
    jax.config.update("jax_enable_compilation_cache", False)
    if any(e < 1 for e in args.episodes) or args.repeats < 1 or args.box2d_rollouts < 1:
        ap.error("--episodes, --repeats and --box2d-rollouts must be positive")
    cfg = physim.WorldConfig()
    rates, compiles = {}, {}
    for e in args.episodes:
        rates[e], compiles[e] = time_physim(cfg, e, args.repeats)
    physim_out = {"n_devices": jax.device_count(),
                  "physim_steps_per_s": {str(e): round(r) for e, r in rates.items()},
                  "physim_compile_s": {str(e): round(c, 2) for e, c in compiles.items()}}
    if args.physim_only:
        print(json.dumps(physim_out))
        return
    latency, throughput = time_env(args.repeats)
    out = {"workload": f"1024 hypotheses x E episodes, {T}-frame rollouts, one controlled puck",
           "device": str(jax.devices()[0]), **physim_out,
           "env_step_latency_s_E1": round(latency, 4),
           "env_episode_steps_per_s_E32": round(throughput, 1)}
    best = {"rate": max(rates.values()), "E": max(rates, key=rates.get),
            "devices": jax.device_count()}
    if args.host_devices > jax.device_count():
        child = _child(args, args.host_devices)
        out[f"physim_steps_per_s_{args.host_devices}_host_devices"] = child["physim_steps_per_s"]
        for e, r in child["physim_steps_per_s"].items():
            if r > best["rate"]:
                best = {"rate": r, "E": int(e), "devices": args.host_devices}
    fresh, bare = time_box2d(cfg, args.box2d_rollouts)
    out.update({
        "box2d_fresh_world_steps_per_s": round(fresh),
        "box2d_bare_steps_per_s": round(bare),
        "best": {"E": best["E"], "devices": best["devices"], "steps_per_s": round(best["rate"])},
        "ratio_vs_box2d_fresh": round(best["rate"] / fresh, 1),
        "ratio_vs_box2d_bare": round(best["rate"] / bare, 1),
    })
    print(json.dumps(out))


def _child(args, n_devices: int) -> dict:
    """Run the physim half of the benchmark on n forced host devices; its JSON."""
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") +
                        f" --xla_force_host_platform_device_count={n_devices}").strip()
    cmd = [sys.executable, "-m", "experiments.benchmark", "--physim-only", "--host-devices", "0",
           "--repeats", str(args.repeats), "--episodes", *map(str, args.episodes)]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    main()
