"""Reproduce the paper: train, evaluate, and write its figures, statistics and a report.

    python -m experiments.reproduce [--quick | --full] --out DIR [--jobs J]
        [--episodes N] [--seeds K] [--preset {paper,fast}] [--no-planner]
        [--belief-episodes N] [--no-belief] [--no-search] [--no-compile-cache] [--curiosity] [--humans [DIR]]

Trains the paper's three models (MLP, MLP + target network, RQN) and the belief-aware agent
(model ``belief``, its own preset and budget) on both tasks (``experiments.train``, one
process per model and task, J at a time, all seeds of one in one vmapped program), plays each
greedy policy, random actions and the EIG planner (``agents.planning.planner``) on the 20 test
conditions, times one decision of the belief network against the planner's scoring
(``experiments.decision_cost``; ``--full`` or ``--decision-cost``), and writes into DIR:

* ``runs/<task>_<model>/seed_<s>/``: the training runs (config, metrics.jsonl, checkpoint) and
  their test games (``eval.jsonl``; a belief run also ``search/eval.jsonl``, its games with
  ``evaluate --search`` :data:`SEARCH_PROPOSALS`, the row "belief + search"); ``baselines/<task>_{random,random_train,eig}/...``: the
  baselines' games (random on the training conditions draws the Figure 3a/b baseline);
* ``reproduce.json``: the settings, the machine (cores, CPU model, jax's version:
  :func:`machine_description`), the wall time of the call and of each job, and the same of
  every earlier call into DIR (``earlier_calls``; the report lists them);
* ``jax_cache/``: JAX's persistent compilation cache of the workers (unless
  ``--no-compile-cache`` or ``$JAX_COMPILATION_CACHE_DIR``, which is used instead): programs
  one worker compiled are loaded, not compiled again, by the other and by every later call
  into DIR (a resumed call, or ``--full`` over a ``--quick`` directory: same programs);
* ``baselines/<task>_decision_cost.json``: seconds per decision of both;
* ``strategies/``: the strategy stage (:func:`experiments.strategies.reproduce_stage`): every
  test game's control periods classified (:mod:`physim.strategies`; the games' frames are the
  ``games.npz`` that ``experiments.evaluate`` writes), the mixes against the people's,
  mass against force, bits per strategy-second; the grain agreement with more than one seed;
* ``humans/`` (``--humans [DIR]``, always in ``--full``): the human benchmark's section
  (:func:`experiments.human_benchmark.reproduce_stage`), read from DIR (an
  ``experiments.human_benchmark`` output; default docs/results/humans, the benchmark of
  record) rather than played again: its table and ``humans/human_benchmark.png``, accuracy
  and bits over the trial, people against each agent, per question;
* with ``--curiosity``: the curiosity agents (:mod:`experiments.curiosity`: ``runs/<reward>/``,
  ``curiosity.json``, ``curiosity.md``), trained after the other jobs and compared with this
  reproduction's random and belief games; the report gets their section;
* ``figures/fig3a.png`` .. ``fig4c.png`` and ``agents.png`` (the agents side by side;
  :mod:`experiments.figures`), ``stats.json`` (every
  number of the report, :mod:`experiments.findings`), ``report.md`` (each figure and number
  beside the paper's, :mod:`experiments.report`) and ``reproduce.json`` (settings, wall times).

Runs that already finished are reused, interrupted ones resume, evaluations whose run changed
are redone: rerunning the same command picks up where it stopped, and ``--full`` over a
``--quick`` directory trains on from the quick runs' checkpoints. ``--quick`` (the default, the
README's main job) is the whole pipeline at 60 episodes, one seed and a cheaper planner (K = 2,
8 candidates), with random's test games standing in for its training-condition games in
Figures 3a/b; ``--full`` is the paper's scale (1,000 episodes) with 3 seeds and the planner's
defaults (K = 4, 16 candidates). Both train the paper's models with the ``fast`` preset, the
one that learns (the ``paper`` preset does not beat random; see docs/agents.md), and the
belief agent with its ``belief`` preset: ``QUICK_BELIEF_EPISODES`` episodes in ``--quick``,
its default budget in ``--full``. Progress: a tqdm bar over the jobs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Optional

from agents.dqn.config import PRESETS, default_episodes, default_preset
from agents.dqn.networks import PAPER_MODELS, program_model
from experiments import figures, findings, report, runs
from experiments.workers import run_module, run_pool
from physim.observer import TARGETS


QUICK_BELIEF_EPISODES = 64
"""The belief agent's training episodes in ``--quick`` (a twelfth of its default budget, so
that the quick reproduction stays under 10 minutes: at 100 episodes with the preset's 8
updates per step, ``make run`` from a fresh clone took 617 s)."""


CURIOSITY_EPISODES = dict(quick=64, full=1000)
"""Training episodes of the curiosity agents (``--curiosity``) per scale."""


SEARCH_PROPOSALS = 8
"""Proposals of the belief agent's search games (``evaluate --search``, over its default 32
hypotheses; docs/agents.md, "Belief + search")."""


@dataclasses.dataclass(frozen=True)
class Scale:
    """How big a reproduction is."""

    episodes: int
    seeds: int
    preset: str = "fast"
    planner_top_k: int = 4
    planner_candidates: int = 16
    planner: bool = True
    train: bool = True  # False: evaluate and report the checkpoints that exist, train nothing
    # random games on the 60 training conditions for the Figure 3a/b baseline (False: its
    # test games stand in, one compiled program fewer)
    random_train: bool = True
    # the environment (smaller only for smoke tests) and the training chunk (None: preset's)
    hypotheses: str = "reference"
    n_frames: int = 40
    chunk_episodes: Optional[int] = None
    # the belief-aware agent (model "belief", its own preset) and its training episodes
    # (None: the belief preset's default, agents.dqn.config.default_episodes)
    belief: bool = True
    belief_episodes: Optional[int] = None
    # time one decision of the belief network against the planner's scoring (--full)
    decision_cost: bool = True
    # the belief runs also play their test games with agents.planning.search: the network's this many
    # best actions, each simulated over the 32 most probable hypotheses (0: not); the 32 is
    # agents.planning.search.SearchConfig.hypotheses, evaluate's --search-hypotheses default
    search: int = SEARCH_PROPOSALS
    # the human benchmark's section: the folder of an experiments.human_benchmark run to read
    # ("" none; --full: docs/results/humans, the benchmark of record)
    humans: str = ""

    def models(self) -> tuple[str, ...]:
        """The trained models of this reproduction, in the report's order."""
        return PAPER_MODELS + (("belief",) if self.belief else ())

    def episodes_of(self, model: str) -> int:
        if model != "belief":
            return self.episodes
        return (default_episodes("belief") if self.belief_episodes is None
                else self.belief_episodes)

    def preset_of(self, model: str) -> str:
        return default_preset("belief") if model == "belief" else self.preset

    def env_args(self) -> list[str]:
        return ["--hypotheses", self.hypotheses, "--frames", str(self.n_frames)]


SCALES = dict(quick=Scale(episodes=60, seeds=1, planner_top_k=2, planner_candidates=8,
                          random_train=False, belief_episodes=QUICK_BELIEF_EPISODES,
                          decision_cost=False),
              full=Scale(episodes=1000, seeds=3, humans="docs/results/humans"))


def run_dir(out: Path, task: str, model: str) -> Path:
    return out / "runs" / f"{task}_{model}"


def seed_dirs(out: Path, task: str, model: str, seeds: int) -> list[Path]:
    return [run_dir(out, task, model) / f"seed_{s}" for s in range(seeds)]


def baseline_dir(out: Path, task: str, policy: str, seed: Optional[int] = None) -> Path:
    d = out / "baselines" / f"{task}_{policy}"
    return d if seed is None else d / f"seed_{seed}"


def _n_rows(path: Path) -> int:
    return len(runs.read_jsonl(path)) if path.exists() else 0


def _stale(eval_file: Path, source: Path) -> bool:
    return not eval_file.exists() or eval_file.stat().st_mtime < source.stat().st_mtime


def train_job(out: Path, scale: Scale, task: str, model: str) -> dict:
    """Train (or resume, or reuse) all seeds of one model on one task, then evaluate each seed
    on the test split. Returns the job's timings."""
    dirs = seed_dirs(out, task, model, scale.seeds)
    episodes = scale.episodes_of(model)
    t0 = time.perf_counter()
    trained = False
    if scale.train and any(_n_rows(d / "metrics.jsonl") < episodes for d in dirs):
        base = ["experiments.train", "--episodes", str(episodes), "--seed", "0",
                "--no-progress"]
        # one seed: train writes DIR itself, so point it at seed_0; several: DIR/seed_<s>
        target = dirs[0] if scale.seeds == 1 else run_dir(out, task, model)
        base += ["--seeds", str(scale.seeds), "--out", str(target)]
        if all((d / "config.json").exists() for d in dirs):
            run_module(base + ["--resume"])
        else:
            chunk = ([] if scale.chunk_episodes is None
                     else ["--chunk-episodes", str(scale.chunk_episodes)])
            run_module(base + ["--task", task, "--model", model, "--preset",
                            scale.preset_of(model),
                            *scale.env_args(), *chunk])
        trained = True
    t1 = time.perf_counter()
    missing = [d for d in dirs if not (d / "metrics.jsonl").exists()]
    if missing:
        raise RuntimeError(f"no training run in {', '.join(map(str, missing))} (--no-train)")
    todo = [d for d in dirs if _stale(d / "eval.jsonl", d / "metrics.jsonl")]
    if todo:
        run_module(["experiments.evaluate", "--split", "test", "--run", *map(str, todo)])
    todo = [d for d in dirs if model == "belief" and scale.search
            and _stale(search_file(d), d / "metrics.jsonl")]
    if todo:  # into DIR/search/eval.jsonl
        run_module(["experiments.evaluate", "--split", "test", "--search", str(scale.search),
                    "--run", *map(str, todo)])
    return dict(job=f"train {task} {model}", train_s=round(t1 - t0, 1) if trained else None,
                eval_s=round(time.perf_counter() - t1, 1))


def search_file(seed_dir: Path) -> Path:
    """The search games of a belief run (``evaluate --search`` without ``--out``)."""
    return seed_dir / "search" / "eval.jsonl"


def baseline_job(out: Path, scale: Scale, task: str, policy: str) -> dict:
    """Random actions on the test split (one game set per seed) and on the training split
    (seed 0), or the EIG planner on the test split (it is deterministic: one seed)."""
    t0 = time.perf_counter()
    common = ["experiments.evaluate", "--model", policy, "--task", task, *scale.env_args()]
    if policy == "random":
        for s in range(scale.seeds):
            d = baseline_dir(out, task, "random", s)
            if not (d / "eval.jsonl").exists():
                run_module(common + ["--seed", str(s), "--split", "test", "--out", str(d)])
        d = baseline_dir(out, task, "random_train", 0)
        if scale.random_train and not (d / "eval.jsonl").exists():
            run_module(common + ["--seed", "0", "--split", "train", "--out", str(d)])
    else:
        d = baseline_dir(out, task, "eig", 0)
        if not (d / "eval.jsonl").exists():
            run_module(common + ["--seed", "0", "--split", "test", "--top-k",
                              str(scale.planner_top_k), "--candidates",
                              str(scale.planner_candidates), "--out", str(d)])
    return dict(job=f"{policy} {task}", eval_s=round(time.perf_counter() - t0, 1))


def cost_file(out: Path, task: str) -> Path:
    return out / "baselines" / f"{task}_decision_cost.json"


def cost_job(out: Path, scale: Scale, task: str, _=None) -> dict:
    """Wall time per decision of the belief network and of the planner's scoring, timed in one
    process (:mod:`experiments.decision_cost`; the network at fresh parameters: its cost does
    not depend on their values)."""
    t0 = time.perf_counter()
    f = cost_file(out, task)
    if not f.exists():
        search = ["--search", str(scale.search)] if scale.search else []
        run_module(["experiments.decision_cost", "--task", task, "--top-k",
                    str(scale.planner_top_k), "--candidates", str(scale.planner_candidates),
                    *search, *scale.env_args(), "--out", str(f)])
    return dict(job=f"decision cost {task}", eval_s=round(time.perf_counter() - t0, 1))


def compile_cache_dir(out: Path, enabled: bool = True) -> Optional[str]:
    """Where the workers keep JAX's persistent compilation cache: ``$JAX_COMPILATION_CACHE_DIR``
    if set (JAX reads it itself: None), else ``DIR/jax_cache`` (None if not ``enabled``)."""
    if not enabled or os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return None
    return str((out / "jax_cache").absolute())


def staggered(names: tuple[str, ...]) -> list[tuple[str, str]]:
    """(task, name) jobs, each name's force job two places after its mass job: m1 mass, m2
    mass, m1 force, m3 mass, m2 force, ... Both tasks of a model compile one program, so with
    two workers its force job starts once the mass job has compiled it (a job later, never
    beside it) and loads it from the persistent cache."""
    out = []
    for i, name in enumerate(names):
        out.append((TARGETS[0], name))
        if i:
            out.append((TARGETS[1], names[i - 1]))
    return out + [(TARGETS[1], names[-1])] if names else out


def job_order(out: Path, scale: Scale) -> list[tuple]:
    """The jobs of a call, in the order they start: (job function, task, model or policy).
    Training first, longest first (the belief agent, then the paper's models), each model's
    two tasks :func:`staggered`; models already trained on both tasks go before the rest
    (their jobs only evaluate, if that: a job that ends at once would otherwise start a
    model's force job beside its mass job); then the baselines and the decision cost,
    except that the first baseline job (the planner's mass games, among the longest jobs)
    goes second, beside the first training job. (Both still compile the reset-table program
    at once, about 20 s each: the two splits pad to one shape. The order was measured only
    together with :func:`job_family`'s families, not alone.)"""
    order = (("belief",) if scale.belief else ()) + ("rqn", "mlp", "mlp_target")
    done = tuple(m for m in order if not scale.train or all(
        _n_rows(d / "metrics.jsonl") >= scale.episodes_of(m)
        for t in TARGETS for d in seed_dirs(out, t, m, scale.seeds)))
    work = [(train_job, t, m) for t, m in
            staggered(done) + staggered(tuple(m for m in order if m not in done))]
    base = [(baseline_job, t, p) for t, p in
            staggered((("eig",) if scale.planner else ()) + ("random",))]
    work = work[:1] + base[:1] + work[1:] + base[1:]
    if scale.belief and scale.planner and scale.decision_cost:
        work += [(cost_job, t, None) for t in TARGETS]
    return work


def run_jobs(out: Path, scale: Scale, jobs: int, progress: bool = True,
             compile_cache: Optional[str] = None) -> list[dict]:
    """Every job of :func:`job_order` in ``jobs`` worker processes (spawned: jax must not be
    forked; one training process keeps about one core busy), with ``compile_cache`` as their
    persistent compilation cache (:func:`compile_cache_dir`). A job waits while one that
    compiles its programs runs (:func:`job_family`)."""
    order = job_order(out, scale)
    return run_pool([(fn, (out, scale, t, x)) for fn, t, x in order], jobs, "reproduce",
                    progress, compile_cache, families=[job_family(fn, x) for fn, _, x in order])


def job_family(fn, name) -> str:
    """The jobs that share compiled programs: a model's training and evaluation programs
    (both tasks, and the plain MLP with MLP + target: :func:`agents.dqn.networks.program_model`),
    a baseline policy's play program (both tasks), the decision-cost jobs."""
    if fn is train_job:
        return f"train {program_model(name)}"
    return f"baseline {name}" if fn is baseline_job else "cost"


def load_records(out: Path, scale: Scale) -> tuple[dict, dict]:
    """(metrics[task][model] = per-seed metrics rows, games[task][policy] = per-seed test
    games, with "random", "random_train" and "eig")."""
    metrics, games = {}, {}
    for t in TARGETS:
        metrics[t], games[t] = {}, {}
        for m in scale.models():
            dirs = seed_dirs(out, t, m, scale.seeds)
            metrics[t][m] = [runs.read_jsonl(d / "metrics.jsonl") for d in dirs]
            games[t][m] = [runs.read_jsonl(d / "eval.jsonl") for d in dirs]
            if m == "belief" and scale.search:
                games[t]["belief_search"] = [runs.read_jsonl(search_file(d)) for d in dirs]
        if scale.planner:
            games[t]["eig"] = [runs.read_jsonl(baseline_dir(out, t, "eig", 0) / "eval.jsonl")]
        games[t]["random"] = [runs.read_jsonl(baseline_dir(out, t, "random", s) / "eval.jsonl")
                              for s in range(scale.seeds)]
        train_file = baseline_dir(out, t, "random_train", 0) / "eval.jsonl"
        games[t]["random_train"] = ([runs.read_jsonl(train_file)] if train_file.exists()
                                    else games[t]["random"])
    return metrics, games


def load_costs(out: Path) -> dict:
    """decision cost per task (experiments.decision_cost's JSON), where measured."""
    return {t: json.loads(cost_file(out, t).read_text()) for t in TARGETS
            if cost_file(out, t).exists()}


def draw_figures(out: Path, metrics: dict, games: dict, threshold: float) -> dict[str, str]:
    """All figures into ``out/figures``; name -> path relative to ``out``."""
    fig = out / "figures"
    paths = {}
    for name, task in (("fig3a", "mass"), ("fig3b", "force")):
        on_train = (baseline_dir(out, task, "random_train", 0) / "eval.jsonl").exists()
        figures.training_curves(fig / f"{name}.png", task, metrics[task],
                                [g for rows in games[task]["random_train"] for g in rows],
                                "training" if on_train else "test")
        paths[name] = f"figures/{name}.png"
    figures.loss_curves(fig / "fig3c.png", metrics)
    paths["fig3c"] = "figures/fig3c.png"
    test = {t: {p: [g for rows in games[t][p] for g in rows]
                for p in ("mlp", "mlp_target", "rqn", "belief", "belief_search", "random",
                          "eig")
                if p in games[t]}
            for t in TARGETS}
    figures.cumulative_reward(fig / "fig3d.png", test, threshold)
    paths["fig3d"] = "figures/fig3d.png"
    figures.agents_bars(fig / "agents.png", test)
    paths["agents"] = "figures/agents.png"
    rqn_actions = {t: [a for g in test[t]["rqn"] for a in g["actions"]] for t in TARGETS}
    figures.direction_histogram(fig / "fig4a.png", rqn_actions)
    paths["fig4a"] = "figures/fig4a.png"
    for name, task in (("fig4b", "mass"), ("fig4c", "force")):
        figures.easing_histogram(fig / f"{name}.png", task, rqn_actions[task],
                                 findings.PAPER_EASING[task])
        paths[name] = f"figures/{name}.png"
    return paths


def analyse(out: Path, scale: Scale, settings: dict) -> dict:
    """Figures, stats.json and report.md from the records in ``out``."""
    from agents.dqn.config import make_config, make_env

    metrics, games = load_records(out, scale)
    cfg = make_config("paper", hypotheses=scale.hypotheses, n_frames=scale.n_frames)
    threshold = make_env(cfg, "test").done_threshold
    paths = draw_figures(out, metrics, games, threshold)
    test_games = {t: {p: g for p, g in games[t].items() if p != "random_train"}
                  for t in TARGETS}
    f = findings.all_findings(metrics, test_games)
    f["decision_cost"] = load_costs(out)
    # the strategy stage: every test game's control periods classified (experiments.strategies)
    from experiments import strategies
    strat = strategies.reproduce_stage(out, grain=scale.seeds > 1)
    if strat is not None:
        f["strategies"] = strat
    if (out / "curiosity.json").exists():  # the curiosity stage (--curiosity)
        f["curiosity"] = json.loads((out / "curiosity.json").read_text())
    if scale.humans:  # the human benchmark's results, read (experiments.human_benchmark)
        from experiments import human_benchmark
        src = Path(scale.humans)
        src = src if src.is_absolute() else Path(__file__).resolve().parents[1] / src
        f["humans"] = human_benchmark.reproduce_stage(out, src)
    runs.atomic_write_text(out / "stats.json", json.dumps(f, indent=1))
    runs.atomic_write_text(out / "report.md", report.render_report(settings, f, paths))
    return f


def machine_description(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """One line naming what produced the numbers: CPU cores, architecture, CPU model (Linux's
    ``cpuinfo``; ``platform.processor()`` elsewhere) and jax's version. Trained agents'
    floats follow XLA's code for the CPU, so a rerun on another model can move them."""
    import jax

    model = ""
    try:
        for line in cpuinfo.read_text().splitlines():
            if line.lower().startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    model = model or platform.processor() or "unknown CPU"
    return f"{os.cpu_count()} CPU cores ({platform.machine()}, {model}; jax {jax.__version__})"


def earlier_calls(out: Path) -> list[dict]:
    """The earlier calls into ``out`` (oldest first: command, wall_s and the jobs' timings),
    from its ``reproduce.json``, so that a report built over several calls (for example the
    paper's models first, then the belief agent) still says what each one took."""
    f = out / "reproduce.json"
    if not f.exists():
        return []
    try:
        last = json.loads(f.read_text())
    except (OSError, ValueError):
        return []
    calls = list(last.get("earlier_calls", []))
    calls.append({k: last[k] for k in ("command", "wall_s", "machine", "timings") if k in last})
    return calls


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.reproduce",
                                 description="Train, evaluate and report the paper's results.")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="small scale (default), about 5 min")
    mode.add_argument("--full", action="store_true", help="the paper's scale, 3 seeds")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--jobs", type=int, default=2, help="processes at a time (one per core)")
    ap.add_argument("--episodes", type=int, help="override the scale's training episodes")
    ap.add_argument("--seeds", type=int, help="override the scale's number of seeds")
    ap.add_argument("--belief-episodes", type=int,
                    help="the belief agent's training episodes (quick: "
                         f"{QUICK_BELIEF_EPISODES}; full: its preset's default)")
    ap.add_argument("--no-belief", action="store_true", help="skip the belief agent")
    ap.add_argument("--no-search", action="store_true",
                    help="do not play the belief runs with search (agents.planning.search)")
    ap.add_argument("--decision-cost", action="store_true",
                    help="time the belief network's decision against the planner's (always "
                         "in --full)")
    ap.add_argument("--preset", choices=[p for p in PRESETS if p != "belief"],
                    help="override the paper models' training preset")
    ap.add_argument("--no-planner", action="store_true", help="skip the EIG planner")
    ap.add_argument("--humans", nargs="?", const="docs/results/humans", metavar="DIR",
                    help="add the human benchmark's section, read from DIR (an "
                         "experiments.human_benchmark output; default docs/results/humans, "
                         "the benchmark of record; always in --full)")
    ap.add_argument("--no-train", action="store_true",
                    help="train nothing: evaluate and report the checkpoints in --out as they "
                         "are (e.g. while a --full run is still training)")
    ap.add_argument("--hypotheses", help="hypothesis space (smoke tests: small:MxF)")
    ap.add_argument("--frames", type=int, help="frames per action (smoke tests: fewer)")
    ap.add_argument("--chunk-episodes", type=int, help="episodes per compiled chunk")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--no-compile-cache", action="store_true",
                    help="do not keep compiled programs in DIR/jax_cache")
    ap.add_argument("--curiosity", action="store_true",
                    help="also train and score the curiosity agents (experiments.curiosity, "
                         "reference space only; quick: 64 episodes, full: 1,000)")
    args = ap.parse_args(argv)
    runs.check_writable(ap, args.out)
    name = "full" if args.full else "quick"
    scale = SCALES[name]
    over = {k: v for k, v in (("episodes", args.episodes), ("seeds", args.seeds),
                              ("belief_episodes", args.belief_episodes),
                              ("preset", args.preset), ("hypotheses", args.hypotheses),
                              ("n_frames", args.frames),
                              ("chunk_episodes", args.chunk_episodes)) if v is not None}
    if args.no_planner:
        over["planner"] = False
    if args.no_belief:
        over["belief"] = False
    if args.no_search:
        over["search"] = 0
    if args.decision_cost:
        over["decision_cost"] = True
    if args.no_train:
        over["train"] = False
    if args.humans:
        over["humans"] = args.humans
    scale = dataclasses.replace(scale, **over)
    if scale.episodes < 1 or scale.seeds < 1 or args.jobs < 1 or (
            scale.belief_episodes is not None and scale.belief_episodes < 1):
        ap.error("--episodes, --belief-episodes, --seeds and --jobs must be >= 1")
    if args.out.exists() and not args.out.is_dir():
        ap.error(f"--out {args.out} exists and is not a directory")
    if scale.humans:  # a missing benchmark fails here, before any job starts
        src = Path(scale.humans)
        src = src if src.is_absolute() else Path(__file__).resolve().parents[1] / src
        if not (src / "human_benchmark.json").exists():
            ap.error(f"--humans: no human_benchmark.json in {src}")
    try:  # a bad hypothesis space or frame count fails here, before any job starts
        from agents.dqn.config import make_config
        make_config(scale.preset, hypotheses=scale.hypotheses, n_frames=scale.n_frames)
    except ValueError as e:
        ap.error(str(e))
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    cache = compile_cache_dir(args.out, not args.no_compile_cache)
    if args.no_compile_cache:  # the workers' own import of physim turns on no cache either
        os.environ["PHYSIM_COMPILE_CACHE"] = "off"
    jobs = run_jobs(args.out, scale, args.jobs, progress=not args.no_progress,
                    compile_cache=cache)
    if args.curiosity:  # after the belief and random games it compares with
        from experiments import curiosity
        t_c = time.perf_counter()
        curiosity.main(["--out", str(args.out), "--seeds", str(scale.seeds), "--episodes",
                        str(CURIOSITY_EPISODES[name]), "--belief", str(args.out / "runs"),
                        "--jobs", str(args.jobs)] + (["--no-train"] if not scale.train else [])
                       + (["--no-progress"] if args.no_progress else []))
        jobs.append(dict(job="curiosity", eval_s=round(time.perf_counter() - t_c, 1)))
    wall = time.perf_counter() - t0
    settings = dict(command="python -m experiments.reproduce " + " ".join(
                        sys.argv[1:] if argv is None else argv),
                    mode=name, wall_s=wall, jobs=args.jobs,
                    machine=machine_description(),
                    **dataclasses.asdict(scale), timings=sorted(jobs, key=lambda r: r["job"]))
    settings["episodes_asked"] = {f"{t}_{m}": scale.episodes_of(m)
                                  for t in TARGETS for m in scale.models()}
    settings["episodes_trained"] = {
        f"{t}_{m}": min(_n_rows(d / "metrics.jsonl") for d in seed_dirs(args.out, t, m, scale.seeds))
        for t in TARGETS for m in scale.models()}
    settings["earlier_calls"] = earlier_calls(args.out)
    analyse(args.out, scale, settings)
    settings["wall_s"] = round(time.perf_counter() - t0, 1)
    runs.atomic_write_text(args.out / "reproduce.json", json.dumps(settings, indent=1))
    print(json.dumps(dict(out=str(args.out), mode=name, wall_s=settings["wall_s"],
                          report=str(args.out / "report.md"))))
    report.print_summary(args.out)  # last: the report's path and the agents against random
    return 0


if __name__ == "__main__":
    sys.exit(main())
