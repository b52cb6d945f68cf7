"""physim.trace_cache: an eager call of the observer's physics program is exported on first
use, and a second process runs the kept program, untraced, with the same results bit for bit
as tracing it."""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import hashlib, json, sys
import jax, jax.numpy as jnp, numpy as np
from physim import observer as O, trace_cache
from physim.conditions import get_split, make_condition_set
from physim.env import PhysimEnv
from physim.hypotheses import small_space

exports = []
real_export = trace_cache._export
trace_cache._export = lambda *a: exports.append(a[1]) or real_export(*a)
traces = []
real_kernel = O._pruned_one_kernel
O._pruned_one_kernel = lambda *a, **k: traces.append(1) or real_kernel(*a, **k)


def digest(tree):
    h = hashlib.sha256()
    for x in jax.tree_util.tree_leaves(tree):
        h.update(np.asarray(x).tobytes())
    return h.hexdigest()


space = small_space(4, 4, seed=0)
test = get_split("test")
conds = make_condition_set(test.pos[:2], test.vel[:2], [0, 2], [1, 3], space)
cfg_obs = O.ObserverConfig(resync_frames=5)  # 8 windows of 5 frames: a program of its own
env = PhysimEnv("force", space=space, conditions=conds, cfg_obs=cfg_obs)
state = env.reset_to(1)
states = [state]
for a in (7, 300, 611):
    states.append(env.step(states[-1], a))
out = dict(steps=digest([(s.obs, s.reward, s.info["world"], s.info["log_posterior"])
                         for s in states]),
           exports=exports, traces=len(traces), committed=bool(states[-1].obs.committed))
if sys.argv[1] == "direct":  # the same step program, traced and run by jit as before
    ep = states[0].pipeline_state
    args = (ep.world.with_solver_state(), ep.true_masses, ep.true_forces, jnp.int32(0),
            jnp.zeros((cfg_obs.n_frames, 2), jnp.float32), O.space_arrays(space).masses,
            O.space_arrays(space).forces, ep.belief.log_posterior, jnp.ones((), bool))
    statics = (env.cfg_world, cfg_obs.window_frames, False)
    via_cache = trace_cache.call("_pruned_any", O._pruned_fn(*statics), args, statics)
    traced = O._pruned_fn(*statics)(*args)
    out["same_as_traced"] = digest(via_cache) == digest(traced)
print(json.dumps(out))
"""


def _child(mode, cache):
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["PHYSIM_COMPILE_CACHE"] = str(cache)
    p = subprocess.run([sys.executable, "-c", CHILD, mode], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_a_second_process_runs_the_kept_program_untraced(tmp_path):
    first = _child("direct", tmp_path / "c")
    kept = sorted(p.name for p in (tmp_path / "c" / "exported").iterdir())
    assert first["exports"] == ["_pruned_any"] and first["traces"] == 1
    assert len(kept) == 1 and kept[0].startswith("_pruned_any-")
    # the exported program gives what tracing gives
    assert first["same_as_traced"]
    assert not first["committed"]  # as a jitted program's, for uncommitted inputs

    second = _child("load", tmp_path / "c")
    assert second["exports"] == [] and second["traces"] == 0  # loaded, not traced
    assert second["steps"] == first["steps"]
    assert sorted(p.name for p in (tmp_path / "c" / "exported").iterdir()) == kept

    # a file cut short reads as missing (the call then traces and writes it again)
    from physim import trace_cache

    path = tmp_path / "c" / "exported" / kept[0]
    assert trace_cache._load(path, "_pruned_any") is not None
    cut = tmp_path / "cut.jaxexport"
    cut.write_bytes(path.read_bytes()[:100])
    assert trace_cache._load(cut, "_pruned_any") is None
