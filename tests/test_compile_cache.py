"""physim.compile_cache: where the default persistent compilation cache lives, and that a
second process loads the programs the first compiled."""

import json
import os
import subprocess
import sys
from pathlib import Path

from physim import compile_cache

ROOT = Path(__file__).resolve().parents[1]


def test_the_folder_follows_the_environment(tmp_path):
    home = {"XDG_CACHE_HOME": str(tmp_path)}
    assert compile_cache.cache_dir(home) == tmp_path / "physim" / "jax"
    assert compile_cache.cache_dir({**home, "PHYSIM_COMPILE_CACHE": str(tmp_path / "c")}) == \
        tmp_path / "c"
    for off in ("off", "0", "False", "no", ""):
        assert compile_cache.cache_dir({**home, "PHYSIM_COMPILE_CACHE": off}) is None
    assert compile_cache.cache_dir({**home, "JAX_COMPILATION_CACHE_DIR": "/x"}) is None


CHILD = r"""
import json
import jax, jax.numpy as jnp, physim
x = jax.jit(lambda v: jnp.cumsum(jnp.sin(v) * 3.0))(jnp.arange(7.0)).block_until_ready()
print(json.dumps(dict(dir=jax.config.jax_compilation_cache_dir, x=x.tolist())))
"""


def _child(env):
    env = {k: v for k, v in {**os.environ, **env}.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    p = subprocess.run([sys.executable, "-c", CHILD], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_a_second_process_loads_what_the_first_compiled(tmp_path):
    env = {"XDG_CACHE_HOME": str(tmp_path)}
    first = _child(env)
    folder = tmp_path / "physim" / "jax"
    assert first["dir"] == str(folder)
    kept = sorted(p.name for p in folder.iterdir())
    assert kept  # a program that compiles in milliseconds is kept too
    second = _child(env)
    assert second["x"] == first["x"]
    assert sorted(p.name for p in folder.iterdir()) == kept  # loaded, nothing new compiled
    off = _child({**env, "PHYSIM_COMPILE_CACHE": "off"})
    assert off["dir"] is None and off["x"] == first["x"]


def test_the_compile_log_names_each_compile(tmp_path):
    log = tmp_path / "compiles.jsonl"
    _child({"PHYSIM_COMPILE_CACHE": "off", "PHYSIM_COMPILE_LOG": str(log)})
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    assert rows and all(set(r) == {"pid", "fun_name", "seconds"} for r in rows)
    assert any("lambda" in r["fun_name"] for r in rows) and all(r["seconds"] >= 0 for r in rows)
    assert len({r["pid"] for r in rows}) == 1


def test_the_first_step_timings_quoted_are_the_run():
    """docs/physics.md's cold and warm first-step times are docs/results/compile/first_step.json's."""
    d = json.loads((ROOT / "docs" / "results" / "compile" / "first_step.json").read_text())
    before, after = d["trees"]["26866d1"], d["trees"]["b7aff59"]
    assert d["repeats"] == 5 and before["result"] == after["result"]  # the same game
    text = " ".join((ROOT / "docs" / "physics.md").read_text().split())
    r = after["ratio_to_first_tree"]
    assert (f"cold {after['cold']['first_s']:.1f} s against {before['cold']['first_s']:.1f} s "
            f"({r['cold']:.2f}x), warm {after['warm']['first_s']:.2f} s against "
            f"{before['warm']['first_s']:.2f} s ({r['warm']:.2f}x). Importing physim takes another "
            f"{after['warm']['import_s']:.1f} s") in text


def test_the_quick_reproduction_programs_quoted_are_the_run():
    """docs/physics.md's table of what reproduce --quick compiles is compile_cost's saved
    summary (docs/results/compile/reproduce_quick.json)."""
    d = json.loads((ROOT / "docs" / "results" / "compile" / "reproduce_quick.json").read_text())
    assert d["returncode"] == 0 and d["command"].startswith("experiments.reproduce --quick")
    text = (ROOT / "docs" / "physics.md").read_text()
    flat = " ".join(text.split())
    assert (f"{d['wall_s']:.0f} s wall in {d['processes']} processes, {d['programs']} distinct "
            f"programs compiled {d['compiles']} times, {d['compile_s']:.0f} s of compiling") in flat
    top = d["longest"][:5]
    for r in top:
        assert any(line.startswith(f"| `{r['fun_name']}` |") and
                   line.endswith(f"| {r['compiles']} | {r['seconds']:.1f} |")
                   for line in text.splitlines()), r
    rest_n = d["compiles"] - sum(r["compiles"] for r in top)
    rest_s = d["compile_s"] - sum(r["seconds"] for r in top)
    assert f"The other {rest_n} compiles, {rest_s:.0f} s together" in flat
