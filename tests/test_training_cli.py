"""experiments.train / experiments.evaluate end to end, at tiny settings (4 x 4 hypotheses, 10
frames per action, a handful of episodes). In-process calls share compiled programs."""

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agents.dqn import training
from agents.dqn.config import TrainConfig, make_config, make_env
from experiments import evaluate, reproduce, train
from experiments.runs import read_jsonl

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--model", "rqn", "--hypotheses", "small:4x4", "--frames", "10", "--chunk-episodes", "2",
        "--set", "target_every=2", "--no-progress"]
# the same settings as TINY: in-process runs and the loop below share one compiled program
TINY_CFG = make_config("paper", model="rqn", hypotheses="small:4x4", n_frames=10,
                       chunk_episodes=2, target_every=2)
FIELDS = {"episode", "target_bits", "mismatched_bits", "steps", "loss", "epsilon"}


def _train(out, *extra):
    assert train.main(TINY + ["--out", str(out), *extra]) == 0


@pytest.fixture(scope="module")
def run4(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs") / "a"
    _train(d, "--episodes", "5", "--seed", "3")
    return d


def test_target_copy_every_k_episodes():
    """Right after the episode that completes a multiple of target_every, target == online;
    during the next episodes they differ (online keeps learning)."""
    cfg = TINY_CFG
    env = make_env(cfg)
    chunk = training.make_chunk_fn(cfg, env)
    carry = training.init_carry(cfg, env, jax.random.PRNGKey(0))
    same = lambda c: all(bool(jnp.array_equal(a, b)) for a, b in zip(
        jax.tree.leaves(c.ts.params), jax.tree.leaves(c.ts.target_params)))
    assert same(carry)
    seen = []
    for target in (1, 2, 3, 4):
        carry, rec = chunk(carry, jnp.int32(target))
        assert int(carry.n_completed) == target and int(rec.n) == 1
        seen.append(same(carry))
    assert seen == [False, True, False, True]



def test_train_writes_config_metrics_checkpoint(run4):
    cfg = json.loads((run4 / "config.json").read_text())
    assert cfg["model"] == "rqn" and cfg["episodes"] == 5 and cfg["seed"] == 3
    rows = read_jsonl(run4 / "metrics.jsonl")
    assert [r["episode"] for r in rows] == list(range(5))
    for r in rows:
        assert FIELDS <= set(r) and 1 <= r["steps"] <= 24 and r["epsilon"] == 0.5
        assert r["loss"] is not None and r["loss"] >= 0
    assert any((run4 / "checkpoint").iterdir())


def test_same_seed_same_metrics(run4, tmp_path):
    _train(tmp_path / "b", "--episodes", "5", "--seed", "3")
    assert (tmp_path / "b" / "metrics.jsonl").read_bytes() == (run4 / "metrics.jsonl").read_bytes()
    _train(tmp_path / "c", "--episodes", "5", "--seed", "4")
    assert (tmp_path / "c" / "metrics.jsonl").read_bytes() != (run4 / "metrics.jsonl").read_bytes()


def test_resume_equals_uninterrupted(run4, tmp_path):
    d = tmp_path / "r"
    _train(d, "--episodes", "2", "--seed", "3")
    # a crash after the metrics of a chunk were written but before its checkpoint: extra line
    with open(d / "metrics.jsonl", "a") as f:
        f.write(json.dumps({"episode": 2, "target_bits": -1.0}) + "\n")
    assert train.main(["--resume", "--seed", "3", "--episodes", "5", "--out", str(d),
                       "--no-progress"]) == 0
    assert (d / "metrics.jsonl").read_bytes() == (run4 / "metrics.jsonl").read_bytes()


def _checkpoint_steps(run_dir):
    return sorted(int(p.name) for p in (run_dir / "checkpoint").iterdir() if p.name.isdigit())


def test_resume_to_more_episodes_keeps_the_overshoot(tmp_path):
    """With parallel episodes the last chunk can finish more episodes than --episodes asked
    for; they wait in metrics_pending.jsonl, and a resume to a larger --episodes logs them, so
    the log equals an uninterrupted run's. Built so that it happens whatever the policy and
    the float rounding: on a force task with one force hypothesis there is nothing to learn,
    the threshold (0.95 x 0 bits) is met by the first action, so both parallel episodes end
    at every step and a run asked for 3 episodes finishes 4."""
    tiny = ["--model", "rqn", "--task", "force", "--hypotheses", "small:4x1", "--frames", "10",
            "--chunk-episodes", "2", "--n-envs", "2", "--seed", "0", "--no-progress"]
    assert train.main(tiny + ["--episodes", "5", "--out", str(tmp_path / "full")]) == 0
    full = read_jsonl(tmp_path / "full" / "metrics.jsonl")
    assert [r["steps"] for r in full] == [1] * 5
    d = tmp_path / "short"
    assert train.main(tiny + ["--episodes", "3", "--out", str(d)]) == 0
    assert len(read_jsonl(d / "metrics.jsonl")) == 3
    assert [r["episode"] for r in read_jsonl(d / train.PENDING)] == [3]
    assert train.main(["--resume", "--episodes", "5", "--out", str(d), "--no-progress"]) == 0
    assert (d / "metrics.jsonl").read_bytes() == (tmp_path / "full" / "metrics.jsonl").read_bytes()
    assert (d / train.PENDING).exists() and [
        r["episode"] for r in read_jsonl(d / train.PENDING)] == [5]


def test_checkpoint_cadence_and_interrupt(run4, tmp_path, monkeypatch):
    """--checkpoint-every: with a long interval only the last chunk is saved, and the run is
    the same; a Ctrl-C saves the last chunk whose metrics were written, and --resume from it
    ends with the uninterrupted run's metrics."""
    d = tmp_path / "long"
    _train(d, "--episodes", "5", "--seed", "3", "--checkpoint-every", "1e9")
    assert _checkpoint_steps(d) == [5]  # chunks end at 2, 4, 5
    assert (d / "metrics.jsonl").read_bytes() == (run4 / "metrics.jsonl").read_bytes()
    _train(tmp_path / "every", "--episodes", "5", "--seed", "3", "--checkpoint-every", "0")
    assert _checkpoint_steps(tmp_path / "every") == [4, 5]  # max_to_keep = 2

    # interrupt while the second chunk's metrics are written: the first chunk is saved
    append, calls = train.runs.append_jsonl, []

    def interrupted(path, rows):
        calls.append(len(rows))
        if len(calls) == 2:
            raise KeyboardInterrupt
        append(path, rows)

    monkeypatch.setattr(train.runs, "append_jsonl", interrupted)
    d = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        _train(d, "--episodes", "5", "--seed", "3", "--checkpoint-every", "1e9")
    monkeypatch.setattr(train.runs, "append_jsonl", append)
    assert _checkpoint_steps(d) == [2] and len(read_jsonl(d / "metrics.jsonl")) == 2
    assert train.main(["--resume", "--out", str(d), "--no-progress"]) == 0
    assert (d / "metrics.jsonl").read_bytes() == (run4 / "metrics.jsonl").read_bytes()
    with pytest.raises(SystemExit):
        train.main(TINY + ["--out", str(tmp_path / "bad"), "--checkpoint-every", "-1"])


def test_latest_step_reads_without_creating(run4, tmp_path):
    """runs.latest_step: a trained run's last checkpoint step; None for a run folder without
    one, and nothing is created there (evaluate and render refuse such a run with it before
    they build an environment)."""
    from experiments import runs

    assert runs.latest_step(run4) == 5
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "config.json").write_text((run4 / "config.json").read_text())
    assert runs.latest_step(empty) is None
    assert sorted(p.name for p in empty.iterdir()) == ["config.json"]
    with pytest.raises(FileNotFoundError, match="holds no checkpoint"):
        evaluate.load_train_state(empty)
    assert sorted(p.name for p in empty.iterdir()) == ["config.json"]


@pytest.mark.slow
def test_seeds_train_in_one_program(run4, tmp_path):
    _train(tmp_path / "s", "--episodes", "5", "--seed", "2", "--seeds", "2")
    rows = {s: read_jsonl(tmp_path / "s" / f"seed_{s}" / "metrics.jsonl") for s in (2, 3)}
    assert all(len(r) == 5 for r in rows.values())
    assert json.loads((tmp_path / "s" / "seed_3" / "config.json").read_text())["seed"] == 3
    # seed 3 inside the vmapped program draws the same conditions as seed 3 alone
    alone = read_jsonl(run4 / "metrics.jsonl")
    assert [r["condition"] for r in rows[3]] == [r["condition"] for r in alone]
    assert [r["condition"] for r in rows[2]] != [r["condition"] for r in rows[3]]


def test_evaluate_run(run4, tmp_path):
    assert evaluate.main(["--run", str(run4), "--split", "test", "--out", str(tmp_path / "e")]) == 0
    games = read_jsonl(tmp_path / "e" / "eval.jsonl")
    assert [g["condition"] for g in games] == list(range(20))
    for g in games:
        k = g["done_step"]
        assert 1 <= k <= 24 and len(g["actions"]) == len(g["target_bits"]) == k
        assert len(g["mismatched_bits"]) == k
        for a, s, e in zip(g["actions"], g["nearest_start"], g["nearest_end"]):
            assert (s is None) == (e is None) == (a % 5 == 0)
            assert s is None or (0.0 < s < 7.3 and 0.0 < e < 7.3)  # inside the 6 x 4 arena
        assert g["solved"] == (sum(g["target_bits"]) >= 0.95 * 2.0) or k == 24


@pytest.mark.slow
def test_evaluate_random_on_train_split(tmp_path):
    assert evaluate.main(["--model", "random", "--task", "mass", "--hypotheses", "small:4x4",
                          "--frames", "10", "--split", "train", "--out", str(tmp_path / "z")]) == 0
    assert len(read_jsonl(tmp_path / "z" / "eval.jsonl")) == 60


@pytest.mark.parametrize("module,args", [
    ("experiments.train", ["--task", "size", "--out", "x"]),
    ("experiments.train", ["--model", "cnn", "--out", "x"]),
    ("experiments.train", ["--set", "double_q=ture", "--out", "x"]),  # not a bool
    ("experiments.train", ["--resume", "--out", "no/such/dir"]),
    ("experiments.evaluate", ["--run", "no/such/dir"]),
    ("experiments.evaluate", ["--model", "oracle", "--task", "mass", "--out", "x"]),
    ("experiments.reproduce", ["--quick", "--full", "--out", "x"]),
    ("experiments.reproduce", ["--out", "x", "--hypotheses", "small:2"]),
])
def test_usage_errors_exit_2(module, args, tmp_path, monkeypatch, capsys):
    """In process (a subprocess per case cost about 5 s of imports each;
    tests/test_cli_output.py runs the train CLI as a command): SystemExit(2), an argparse
    error line last, nothing created, and no compilation cache folder set on the way."""
    import importlib
    monkeypatch.chdir(tmp_path)
    cache = jax.config.jax_compilation_cache_dir
    with pytest.raises(SystemExit) as e:
        importlib.import_module(module).main(args)
    assert e.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert "error:" in last
    assert not (tmp_path / "x").exists()
    assert jax.config.jax_compilation_cache_dir == cache


def test_set_reads_bools_both_ways(tmp_path):
    for value, want in (("true", True), ("YES", True), ("1", True), ("False", False),
                        ("no", False), ("0", False)):
        ap, args = train.parse_args(["--model", "belief", "--out", str(tmp_path / "x"),
                                     "--set", f"belief_frames={value}"])
        cfg, _ = train.config_from_args(ap, args)
        assert cfg.belief_frames is want, value
    assert not (tmp_path / "x").exists()


def test_a_models_defaults_are_its_presets():
    """A field left out takes the preset's value, and the preset defaults to the model's."""
    assert TrainConfig(model="belief") == make_config("belief")
    assert TrainConfig(preset="belief").model == "belief"
    assert TrainConfig() == make_config("paper") and TrainConfig().model == "rqn"
    assert TrainConfig(model="mlp", preset="fast") == make_config("fast", model="mlp")
    belief, paper = make_config("belief"), make_config("paper")
    assert (belief.gamma, belief.n_envs, belief.episodes) == (0.0, 16, 800)
    assert (paper.gamma, paper.n_envs, paper.episodes, paper.learning_rate) == (
        0.99, 1, 1000, 1e-4)
    assert TrainConfig(model="belief", gamma=0.5).gamma == 0.5
    with pytest.raises(ValueError, match="unknown preset"):
        TrainConfig(preset="custom")


def test_an_earlier_config_loads_when_its_removed_options_were_off():
    """config.json of an earlier version names options physim no longer has: the run loads
    when they were off, and is refused with a message when one was in use."""
    fields = json.loads(make_config("belief").to_json())
    old = dict(fields, belief_head="gated", belief_table=False, label_actions=0,
               reward_target="realized", train_conditions=0)
    assert TrainConfig.from_json(json.dumps(old)) == make_config("belief")
    with pytest.raises(ValueError, match="label_actions"):
        TrainConfig.from_json(json.dumps(dict(fields, label_actions=4)))
    with pytest.raises(ValueError, match="belief_head"):
        TrainConfig.from_json(json.dumps(dict(fields, belief_head="near")))
    # the earlier dataclass defaults, written by every run: the head is the belief model's
    rqn = json.loads(make_config("fast").to_json())
    old_rqn = dict(rqn, belief_head="actions", belief_table=True, expected_truths=8)
    assert TrainConfig.from_json(json.dumps(old_rqn)) == make_config("fast")
    with pytest.raises(ValueError, match="unknown TrainConfig fields"):
        TrainConfig.from_json(json.dumps(dict(fields, warp_drive=1)))


def test_existing_run_is_not_overwritten(run4):
    before = (run4 / "metrics.jsonl").read_bytes()
    with pytest.raises(SystemExit) as e:
        train.main(TINY + ["--out", str(run4), "--episodes", "5"])
    assert e.value.code == 2
    assert (run4 / "metrics.jsonl").read_bytes() == before


def test_resume_keeps_the_runs_seed(run4, tmp_path):
    """--resume without --seed continues the run's own seed; another seed is refused (the
    checkpoint's PRNG stream is the run's seed's), and nothing is written."""
    d = tmp_path / "copy"
    shutil.copytree(run4, d)
    before = (d / "metrics.jsonl").read_bytes()
    with pytest.raises(SystemExit) as e:
        train.main(["--resume", "--seed", "5", "--out", str(d), "--no-progress"])
    assert e.value.code == 2
    assert (d / "metrics.jsonl").read_bytes() == before
    assert train.main(["--resume", "--out", str(d), "--no-progress"]) == 0
    assert json.loads((d / "config.json").read_text())["seed"] == 3
    assert (d / "metrics.jsonl").read_bytes() == before


FIGURES = ("fig3a", "fig3b", "fig3c", "fig3d", "agents", "fig4a", "fig4b", "fig4c")


def test_reproduce_analysis_writes_figures_stats_report(run4, tmp_path):
    """reproduce.analyse on real records (the tiny run and its test games in every slot: the
    analysis does not care which policy played them) writes every figure, stats.json whose
    numbers are the records' own, and a report that shows them beside the paper's."""
    games = tmp_path / "g"
    assert evaluate.main(["--run", str(run4), "--split", "test", "--out", str(games)]) == 0
    out = tmp_path / "rep"
    scale = reproduce.Scale(episodes=5, seeds=1, planner=False, hypotheses="small:4x4",
                            n_frames=10)
    for t in ("mass", "force"):
        for m in ("mlp", "mlp_target", "rqn", "belief"):
            d = reproduce.seed_dirs(out, t, m, 1)[0]
            d.mkdir(parents=True)
            shutil.copy(run4 / "metrics.jsonl", d)
            shutil.copy(games / "eval.jsonl", d)
        reproduce.search_file(d).parent.mkdir()  # the belief run's search games
        shutil.copy(games / "eval.jsonl", reproduce.search_file(d))
        for p in ("random", "random_train"):
            d = reproduce.baseline_dir(out, t, p, 0)
            d.mkdir(parents=True)
            shutil.copy(games / "eval.jsonl", d)
    timings = [dict(job="train mass rqn", train_s=None, eval_s=1.0),
               dict(job="train force rqn", train_s=3.0, eval_s=1.0)]
    # an earlier call into the same directory (its reproduce.json) is carried on and listed
    (out / "reproduce.json").write_text(json.dumps(dict(
        command="first --no-belief", wall_s=1234.0, machine="test",
        timings=[dict(job="train mass mlp", train_s=500.0, eval_s=20.0)])))
    settings = dict(command="test", wall_s=1.0, machine="test", timings=timings,
                    earlier_calls=reproduce.earlier_calls(out), **dataclasses.asdict(scale))
    assert [c["command"] for c in settings["earlier_calls"]] == ["first --no-belief"]
    reproduce.analyse(out, scale, settings)
    report = (out / "report.md").read_text()
    assert "| `first --no-belief` | 1234 s | train mass mlp 500 + 20 |" in report
    assert "| `test` | 1 s | train mass rqn 1; train force rqn 3 + 1 |" in report
    # a call that reused a finished training run says so beside its wall time
    assert "Wall time of this call: 1 s on test (1 of 2 training jobs reused" in report
    for name in FIGURES:
        png = out / "figures" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size < 200_000
        assert f"(figures/{name}.png)" in report
    for paper in ("bounce-out", "cubic-in-out", "t(38) = 3.6", "t(18) = 2.4"):
        assert paper in report
    stats = json.loads((out / "stats.json").read_text())
    rows = read_jsonl(games / "eval.jsonl")
    tvm = stats["tasks"]["force"]["target_vs_mismatched"]["mlp"]
    assert tvm["target"]["mean"] == pytest.approx(np.mean([sum(g["target_bits"]) for g in rows]))
    n_control = sum(a % 5 != 0 for g in rows for a in g["actions"])
    assert stats["tasks"]["mass"]["distance"]["rqn"]["n_control_actions"] == n_control
    loss = [r["loss"] for r in read_jsonl(run4 / "metrics.jsonl")]
    assert stats["tasks"]["mass"]["loss"]["rqn"]["last_mean"] == pytest.approx(loss[-1])
    side = stats["tasks"]["mass"]["side_by_side"]
    assert set(side) == {"mlp", "mlp_target", "rqn", "belief", "belief_search", "random"}
    done = [g["done_step"] for g in rows]
    assert side["belief"]["done_step"]["mean"] == pytest.approx(np.mean(done))
    assert side["belief"]["bits_after"]["1"] == pytest.approx(
        np.mean([g["target_bits"][0] for g in rows]))
    assert "## The agents side by side" in report and "| mass | belief |" in report
    assert "| mass | belief + search |" in report


def test_reproduce_names_the_cpu_model(tmp_path):
    """reproduce.json's machine line names the CPU model (trained floats follow XLA's code for
    it) and jax's version; without a readable cpuinfo it still names cores and jax."""
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: Test CPU 9000\n")
    line = reproduce.machine_description(info)
    assert "Test CPU 9000" in line and f"jax {jax.__version__}" in line
    assert line.startswith(f"{os.cpu_count()} CPU cores (")
    bare = reproduce.machine_description(tmp_path / "missing")
    assert "Test CPU" not in bare and f"jax {jax.__version__}" in bare


def test_reproduce_compile_cache_folder(tmp_path, monkeypatch):
    """reproduce's workers keep compiled programs in DIR/jax_cache unless told not to or
    JAX_COMPILATION_CACHE_DIR is set (then JAX uses that itself); the worker initializer
    points JAX at the folder."""
    from experiments import workers

    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    assert reproduce.compile_cache_dir(tmp_path) == str((tmp_path / "jax_cache").absolute())
    assert reproduce.compile_cache_dir(tmp_path, enabled=False) is None
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "mine"))
    assert reproduce.compile_cache_dir(tmp_path) is None
    before = jax.config.jax_compilation_cache_dir
    try:
        workers._init_worker(str(tmp_path / "c"))
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "c")
        workers._init_worker(None)  # None: JAX's own setting stays
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "c")
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


def test_workers_keep_to_their_own_cpus():
    """run_pool's pinning: worker i of J keeps to the i-th equal share of the pool's CPUs (none
    when there are fewer CPUs than jobs); the initializer applies it to its own process."""
    import multiprocessing

    from experiments import workers

    assert workers.worker_cpus(0, 2, [0, 1]) == {0}
    assert workers.worker_cpus(1, 2, [1, 0]) == {1}
    assert workers.worker_cpus(2, 2, [0, 1]) == {0}  # a replacement worker
    assert workers.worker_cpus(1, 2, range(16)) == set(range(8, 16))
    assert workers.worker_cpus(0, 3, [0, 1]) is None
    assert workers.worker_cpus(0, 1, [0, 1]) == {0, 1}
    mine = sorted(os.sched_getaffinity(0))
    counter = multiprocessing.get_context("spawn").Value("i", 0)
    before = jax.config.jax_compilation_cache_dir
    try:
        workers._init_worker(before, counter, 1, mine)  # one job: all of this process's CPUs
        assert sorted(os.sched_getaffinity(0)) == mine and counter.value == 1
        if len(mine) >= 2:
            workers._init_worker(before, counter, 2, mine)  # the second of two: the top half
            assert sorted(os.sched_getaffinity(0)) == mine[len(mine) // 2:]
    finally:
        os.sched_setaffinity(0, mine)
        jax.config.update("jax_compilation_cache_dir", before)


def test_reproduce_staggers_each_models_two_tasks():
    """Every (task, model) job once; a model's force job comes two places after its mass
    job, so with two workers it never starts beside it (it loads the shared program)."""
    names = ("belief", "rqn", "mlp", "mlp_target")
    jobs = reproduce.staggered(names)
    assert sorted(jobs) == sorted((t, m) for t in ("mass", "force") for m in names)
    for m in names:
        assert jobs.index(("force", m)) - jobs.index(("mass", m)) >= 2
    assert reproduce.staggered(("random",)) == [("mass", "random"), ("force", "random")]


def _timed_job(name, seconds, write=None, wait_for=None, timeout=120.0):
    """A pool job: touches ``write`` when it starts, waits (at most ``timeout`` s) for
    ``wait_for`` to exist, then sleeps ``seconds``; says whether it saw ``wait_for``."""
    import time
    start = time.time()
    if write:
        Path(write).touch()
    saw = None
    if wait_for:
        while not Path(wait_for).exists() and time.time() < start + timeout:
            time.sleep(0.02)
        saw = Path(wait_for).exists()
    time.sleep(seconds)
    return {"job": name, "start": start, "end": time.time(), "saw": saw}


def test_pool_keeps_a_family_apart(tmp_path):
    """run_pool starts a job beside one of its own family (they compile the same programs)
    only when nothing else can run; otherwise the next job in order that can. Ordered by
    events, not by sleeps: a1 runs until c has started (with a2 scheduled in c's place, c
    would wait for a1's end and a1 would time out), so the test holds on a loaded machine,
    where the workers' start-up can take longer than any sleep."""
    from experiments.workers import next_job, run_pool

    fam = ["a", "b", "a", None, "b"]
    assert next_job([0, 1, 2], fam, set()) == 0
    assert next_job([2, 3, 4], fam, {"a"}) == 1  # 2 waits for its family; 3 has none
    assert next_job([2, 4], fam, {"a", "b"}) == 0  # every one waits: the first starts
    c_started = str(tmp_path / "c_started")
    work = [(_timed_job, ("a1", 0.1, None, c_started)), (_timed_job, ("a2", 0.1)),
            (_timed_job, ("c", 0.1, c_started))]
    with pytest.raises(ValueError):
        run_pool(work, 2, "test", progress=False, families=["a"])
    got = {r["job"]: r for r in run_pool(work, 2, "test", progress=False,
                                          families=["a", "a", "c"])}
    # in order a2 would start beside a1; c is taken instead, while a1 still runs
    assert got["a1"]["saw"] is True
    assert got["c"]["start"] < got["a1"]["end"]
    # and a2 starts only once a1 or c has ended
    assert got["a2"]["start"] >= min(got["a1"]["end"], got["c"]["end"])


def test_reproduce_families_and_the_first_baseline_second(tmp_path):
    scale = reproduce.SCALES["quick"]
    order = reproduce.job_order(tmp_path, scale)
    assert [(t, x) for fn, t, x in order[:2]] == [("mass", "belief"), ("mass", "eig")]
    fam = {(t, x): reproduce.job_family(fn, x) for fn, t, x in order}
    assert fam["mass", "mlp"] == fam["force", "mlp_target"] != fam["mass", "rqn"]
    assert fam["mass", "eig"] == fam["force", "eig"] != fam["mass", "random"]
    assert len(order) == len(fam) == 12


def test_reproduce_runs_trained_models_first(tmp_path):
    """A model already trained on both tasks (its metrics rows all there) goes first, so
    that its quick jobs do not start another model's force job beside its mass job."""
    scale = reproduce.SCALES["full"]
    for t in ("mass", "force"):
        for d in reproduce.seed_dirs(tmp_path, t, "rqn", scale.seeds):
            d.mkdir(parents=True)
            (d / "metrics.jsonl").write_text("{}\n" * scale.episodes)
    trained = [(t, m) for fn, t, m in reproduce.job_order(tmp_path, scale)
               if fn is reproduce.train_job]
    assert trained[:2] == [("mass", "rqn"), ("force", "rqn")]
    assert trained[2:] == reproduce.staggered(("belief", "mlp", "mlp_target"))
    fresh = [(t, m) for fn, t, m in reproduce.job_order(tmp_path / "empty", scale)
             if fn is reproduce.train_job]
    assert fresh == reproduce.staggered(("belief", "rqn", "mlp", "mlp_target"))


@pytest.mark.slow
def test_reproduce_end_to_end_tiny(tmp_path):
    """The whole pipeline at tiny settings, the belief runs' search games included; a second
    run with --no-search reuses everything (nothing retrained), plays no search games and
    reports no search row among the agents."""
    out = tmp_path / "r"
    cmd = [sys.executable, "-m", "experiments.reproduce", "--out", str(out), "--episodes", "4",
           "--belief-episodes", "4", "--decision-cost", "--hypotheses", "small:4x4",
           "--frames", "10", "--chunk-episodes", "2", "--no-progress"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=3000)
    assert p.returncode == 0, p.stderr[-3000:]
    for t in ("mass", "force"):
        for m in ("mlp", "mlp_target", "rqn", "belief"):
            d = reproduce.seed_dirs(out, t, m, 1)[0]
            assert len(read_jsonl(d / "metrics.jsonl")) == 4
            assert len(read_jsonl(d / "eval.jsonl")) == 20
        assert len(read_jsonl(reproduce.baseline_dir(out, t, "eig", 0) / "eval.jsonl")) == 20
        assert len(read_jsonl(reproduce.baseline_dir(out, t, "random", 0) / "eval.jsonl")) == 20
        assert not reproduce.baseline_dir(out, t, "random_train").exists()  # --quick: none
        searched = reproduce.search_file(reproduce.seed_dirs(out, t, "belief", 1)[0])
        assert len(read_jsonl(searched)) == 20
        cost = json.loads(reproduce.cost_file(out, t).read_text())
        assert cost["planner_s"] > cost["policy_s"] > 0 and cost["search_s"] > 0
    assert all((out / "figures" / f"{n}.png").exists() for n in FIGURES)
    assert "| mass | belief + search |" in (out / "report.md").read_text()
    metrics = (reproduce.seed_dirs(out, "mass", "rqn", 1)[0] / "metrics.jsonl").read_bytes()
    for t in ("mass", "force"):
        shutil.rmtree(reproduce.search_file(reproduce.seed_dirs(out, t, "belief", 1)[0]).parent)
    p = subprocess.run(cmd + ["--no-search"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert (reproduce.seed_dirs(out, "mass", "rqn", 1)[0] / "metrics.jsonl").read_bytes() == metrics
    timings = json.loads((out / "reproduce.json").read_text())["timings"]
    assert all(r.get("train_s") is None for r in timings)
    for t in ("mass", "force"):
        assert not reproduce.search_file(reproduce.seed_dirs(out, t, "belief", 1)[0]).exists()
    # no search row among the agents (the reused decision-cost file still times the search)
    assert "| mass | belief + search |" not in (out / "report.md").read_text()


@pytest.mark.slow
def test_protocol_tiny(tmp_path):
    """The timed protocol at tiny settings: its runs, test games, random baseline and
    protocol.json with wall times and the Welch tests."""
    out = tmp_path / "p"
    cmd = [sys.executable, "-m", "experiments.protocol", "--preset", "fast", "--episodes", "3",
           "--models", "mlp", "--tasks", "mass", "--hypotheses", "small:4x4", "--frames", "10",
           "--chunk-episodes", "3", "--no-progress", "--out", str(out)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=1500)
    assert p.returncode == 0, p.stderr[-3000:]
    assert len(read_jsonl(out / "mass_mlp" / "metrics.jsonl")) == 3
    assert json.loads((out / "mass_mlp" / "config.json").read_text())["hypotheses"] == "small:4x4"
    assert len(read_jsonl(out / "mass_mlp" / "eval.jsonl")) == 20
    assert len(read_jsonl(out / "mass_random" / "eval.jsonl")) == 20
    result = json.loads((out / "protocol.json").read_text())
    (run,) = result["runs"]
    assert run["model"] == "mlp" and run["train_wall_s"] > 0 and run["eval_wall_s"] > 0
    assert result["random_eval_wall_s"]["mass"] > 0 and result["wall_s"] > run["train_wall_s"]
    assert set(run["test_vs_random"]["welch"]) >= {"done_step", "target_bits"}


def test_ewma_matches_pandas_definition_and_skips_missing():
    from experiments.figures import ewma

    a = 2.0 / 3.0  # span 2
    x = [1.0, 2.0, 3.0]
    w = lambda n: [(1 - a) ** i for i in range(n)][::-1]  # noqa: E731
    want = [np.dot(w(k + 1), x[:k + 1]) / sum(w(k + 1)) for k in range(3)]
    np.testing.assert_allclose(ewma(x, 2), want)
    got = ewma([None, None] + x, 2)  # the loss is null before the replay buffer fills
    assert np.isnan(got[:2]).all()
    np.testing.assert_allclose(got[2:], want)


def test_atomic_write_keeps_the_old_file_on_failure_and_honours_the_umask(tmp_path):
    """A writer that fails leaves the previous file and no temporary behind; a new file gets
    0o666 less the umask, as open() gives (tempfile.mkstemp's 0o600 hid reports)."""
    import os
    from experiments import runs
    target = tmp_path / "report.md"
    runs.atomic_write_text(target, "first")
    old_umask = os.umask(0o022)
    os.umask(old_umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~old_umask

    def broken(tmp):
        Path(tmp).write_text("half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        runs.atomic_write(target, broken)
    assert target.read_text() == "first" and [p.name for p in tmp_path.iterdir()] == ["report.md"]
