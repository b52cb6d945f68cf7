"""The curiosity agents end to end: train, play, score by the exact observer, compare, report.

    python -m experiments.curiosity --out DIR [--episodes N] [--seeds 3] [--jobs 2]
        [--preplay 8] [--belief GAMES] [--no-train] [--no-progress]

Writes into DIR:

* ``runs/<reward>/seed_<s>/``: one ``experiments.train --reward <reward> --seeds K`` run per
  intrinsic reward (both rewards' trainings side by side, one worker each); reused when
  finished, resumed when not. Their training does not depend on the task (the observer is
  off and the predictor learns the world's dynamics), so each run is scored on both tasks:
  ``eval.jsonl`` (mass, the runs' own task) and ``force/eval.jsonl`` (``evaluate --task
  force``), greedy; the learning-progress runs also with preplay (``preplay/``,
  ``force/preplay/``: ``evaluate --preplay N``); ``fidelity/<task>/eval.jsonl``: random play
  with the run's predictor watching (:mod:`experiments.curiosity_fidelity`).
* ``baselines/<task>_random/seed_<s>/eval.jsonl``: random actions, one game set per seed.
* ``preplay_cost.json``: seconds per decision of preplay and of the EIG planner (K = 4, 16
  candidates), timed in one process on test game 0 (:func:`preplay_cost`).
* ``curiosity.json``: every number of the comparison (:func:`summarize`): per task and agent
  the actions to 95% (mean, sd, seeds' means), bits after 1, 2, 3 actions, target against
  mismatched bits, Welch's p against random and against the belief agent; the reward
  fidelity; the preplay cost; the wall times. ``curiosity.md``: the same as Markdown
  (:func:`markdown`), the section that ``experiments.reproduce`` adds to its report.

The belief agent's games are the reproduction of record's (``--belief``, default
``docs/results/games/runs``: ``<task>_belief/seed_<s>/eval.jsonl``): training it again takes
as long as everything here.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from agents.curiosity.config import REWARDS
from experiments import runs
from experiments import stats as S
from experiments.workers import run_module, run_pool
from physim.observer import TARGETS

ROOT = Path(__file__).resolve().parents[1]
BELIEF_GAMES = ROOT / "docs" / "results" / "games" / "runs"
PREPLAY_PROPOSALS = 8
LABELS = {"learning_progress": "learning progress", "prediction_error": "prediction error",
          "learning_progress+preplay": "learning progress + preplay", "random": "random",
          "belief": "belief agent"}
ALPHA = 0.01  # the goal: beat random at p < 0.01 on both tasks


def seed_dirs(out: Path, reward: str, seeds: int) -> list[Path]:
    return [out / "runs" / reward / f"seed_{s}" for s in range(seeds)]


def games_dir(seed_dir: Path, task: str, preplay: bool = False) -> Path:
    """Where ``evaluate`` puts a curiosity run's games on ``task`` (its own task: mass)."""
    d = seed_dir if task == TARGETS[0] else seed_dir / task
    return d / "preplay" if preplay else d


def fidelity_dir(seed_dir: Path, task: str) -> Path:
    return seed_dir / "fidelity" / task


def _rows(path: Path) -> int:
    return len(runs.read_jsonl(path)) if path.exists() else 0


def _stale(f: Path, source: Path) -> bool:
    return not f.exists() or f.stat().st_mtime < source.stat().st_mtime


def reward_job(out: Path, reward: str, episodes: int, seeds: int, preplay: int,
               train: bool) -> dict:
    """Train (or resume, or reuse) one reward's seeds, then play their test games on both
    tasks (greedy; with preplay for learning progress) and the random fidelity games."""
    dirs = seed_dirs(out, reward, seeds)
    t0 = time.perf_counter()
    trained = False
    if train and any(_rows(d / "metrics.jsonl") < episodes for d in dirs):
        base = ["experiments.train", "--episodes", str(episodes), "--no-progress", "--seeds",
                str(seeds), "--out", str(out / "runs" / reward)]
        if all((d / "config.json").exists() for d in dirs):
            run_module(base + ["--resume"])
        else:
            run_module(base + ["--reward", reward, "--seed", "0"])
        trained = True
    t1 = time.perf_counter()
    for task in TARGETS:
        todo = [d for d in dirs if _stale(games_dir(d, task) / "eval.jsonl", d / "metrics.jsonl")]
        if todo:
            run_module(["experiments.evaluate", "--split", "test", "--task", task, "--run",
                        *map(str, todo)])
        if reward == "learning_progress" and preplay:
            todo = [d for d in dirs if _stale(games_dir(d, task, True) / "eval.jsonl",
                                              d / "metrics.jsonl")]
            if todo:
                run_module(["experiments.evaluate", "--split", "test", "--task", task,
                            "--preplay", str(preplay), "--run", *map(str, todo)])
    from experiments import curiosity_fidelity
    todo = [d for d in dirs if any(_stale(fidelity_dir(d, t) / "eval.jsonl",
                                          d / "metrics.jsonl") for t in TARGETS)]
    if todo:
        curiosity_fidelity.fidelity(todo, 0, games_out=fidelity_dir)
    return dict(job=f"curiosity {reward}", train_s=round(t1 - t0, 1) if trained else None,
                eval_s=round(time.perf_counter() - t1, 1))


def random_job(out: Path, task: str, seeds: int) -> dict:
    t0 = time.perf_counter()
    for s in range(seeds):
        d = out / "baselines" / f"{task}_random" / f"seed_{s}"
        if not (d / "eval.jsonl").exists():
            run_module(["experiments.evaluate", "--model", "random", "--task", task, "--seed",
                        str(s), "--split", "test", "--out", str(d)])
    return dict(job=f"random {task}", eval_s=round(time.perf_counter() - t0, 1))


def preplay_cost(run_dir: Path, task: str, proposals: int, top_k: int = 4,
                 candidates: int = 16, repeats: int = 10) -> dict:
    """Seconds per decision (medians) on test game 0 after its passive window, one game,
    jitted: the curiosity agent's greedy choice, its preplay choice (N proposals) and the EIG
    planner's scoring (K truths, C candidates; ``agents.planning.planner.plan``)."""
    import dataclasses

    import jax

    from agents.curiosity import config as cc, play as cp
    from agents.planning import planner
    from experiments.decision_cost import median_seconds
    from experiments.evaluate import load_curiosity
    from physim import observer as O

    cfg, q_ts, pred = load_curiosity(run_dir)
    cfg = dataclasses.replace(cfg, task=task)
    env = cc.make_env(cfg, "test")
    gs = cp.start(cfg, env, jax.numpy.zeros((1,), jax.numpy.int32))
    key = jax.random.PRNGKey(0)
    out = dict(task=task, proposals=proposals, planner_top_k=top_k,
               planner_candidates=candidates, repeats=repeats)
    for policy in ("greedy", "preplay"):
        act = jax.jit(cp._act_fn(cfg, policy, proposals, q_ts.apply_fn))
        out[f"{policy}_s"] = median_seconds(lambda: act((q_ts.params, pred), key, gs), repeats)
    pcfg = planner.PlannerConfig(top_k=top_k, n_candidates=candidates)
    ep = env.reset_to(0).pipeline_state
    space = O.space_arrays(env.space)
    score = jax.jit(lambda k: planner.plan(pcfg, env.cfg_world, env.cfg_obs, space, env.target,
                                           ep.belief, ep.world, ep.cursor, k)["action"])
    out["planner_s"] = median_seconds(lambda: score(key), max(3, repeats // 2))
    out["planner_over_preplay"] = out["planner_s"] / out["preplay_s"]
    return out


def cost_job(out: Path, task: str, proposals: int) -> dict:
    t0 = time.perf_counter()
    f = out / f"preplay_cost_{task}.json"
    if not f.exists():
        c = preplay_cost(seed_dirs(out, "learning_progress", 1)[0], task, proposals)
        runs.atomic_write_text(f, json.dumps(c, indent=1))
    return dict(job=f"preplay cost {task}", eval_s=round(time.perf_counter() - t0, 1))


def _pooled(files: list[Path]) -> list[dict]:
    return [r for f in files for r in runs.read_jsonl(f)]


def _bits_after(rows: list[dict]) -> dict:
    c = S.cumulative(rows)
    return {str(k): float(np.mean(c[:, k - 1])) for k in (1, 2, 3)}


def agent_summary(per_seed: list[list[dict]], random_rows, belief_rows) -> dict:
    """One agent's games on one task (a list of seeds' rows): actions to 95%, bits after
    1, 2, 3, target against mismatched, Welch's tests against random and the belief agent."""
    rows = [r for s in per_seed for r in s]
    g = S.per_game(rows)
    out = dict(games=len(rows), done_step=S.describe(g["done_step"]),
               per_seed=[float(np.mean([r["done_step"] for r in s])) for s in per_seed],
               bits_after=_bits_after(rows), target_bits=S.describe(g["target_bits"]),
               mismatched_bits=S.describe(g["mismatched_bits"]),
               target_vs_mismatched=S.welch(g["target_bits"], g["mismatched_bits"]))
    for name, other in (("random", random_rows), ("belief", belief_rows)):
        if other:
            o = S.per_game(other)
            out[f"vs_{name}"] = S.welch(g["done_step"], o["done_step"])
            out[f"bits_at_3_vs_{name}"] = S.welch(g["target_bits_at_3"], o["target_bits_at_3"])
    return out


def summarize(out: Path, seeds: int, belief_games: Path, preplay: int) -> dict:
    """Every number of the comparison (module docstring) from the files in ``out``."""
    try:  # the repository's own games by their path in it
        where = str(Path(belief_games).absolute().relative_to(ROOT))
    except ValueError:
        where = str(belief_games)
    result = dict(seeds=seeds, belief_games=where, tasks={}, fidelity={})
    agents = [(r, False) for r in REWARDS] + ([("learning_progress", True)] if preplay else [])
    for task in TARGETS:
        rnd = [runs.read_jsonl(out / "baselines" / f"{task}_random" / f"seed_{s}" / "eval.jsonl")
               for s in range(seeds)]
        bel = [runs.read_jsonl(belief_games / f"{task}_belief" / f"seed_{s}" / "eval.jsonl")
               for s in range(seeds)
               if (belief_games / f"{task}_belief" / f"seed_{s}" / "eval.jsonl").exists()]
        rnd_rows, bel_rows = [r for s in rnd for r in s], [r for s in bel for r in s]
        t = result["tasks"][task] = {}
        for reward, pre in agents:
            per_seed = [runs.read_jsonl(games_dir(d, task, pre) / "eval.jsonl")
                        for d in seed_dirs(out, reward, seeds)]
            t[reward + ("+preplay" if pre else "")] = agent_summary(per_seed, rnd_rows, bel_rows)
        t["random"] = agent_summary(rnd, [], bel_rows)
        if bel:
            t["belief"] = agent_summary(bel, rnd_rows, [])
        from experiments.curiosity_fidelity import correlations
        result["fidelity"][task] = {
            reward: correlations(_pooled([fidelity_dir(d, task) / "eval.jsonl"
                                          for d in seed_dirs(out, reward, seeds)]))
            for reward in REWARDS}
    result["preplay_cost"] = {t: json.loads((out / f"preplay_cost_{t}.json").read_text())
                              for t in TARGETS if (out / f"preplay_cost_{t}.json").exists()}
    return result


def _ms(d):
    return f"{d['mean']:.2f} +- {d['sd']:.2f}"


def _p(w):
    return f"{w['p']:.2g}"


def markdown(result: dict, level: int = 2) -> str:
    """The comparison as Markdown: the agents' table, the reward fidelity, preplay's cost."""
    h = "#" * level
    out = [f"{h} Curiosity agents: a learned predictor's reward in place of the observer's", "",
           "Each agent learns from its own predictor's prediction error or learning progress "
           "and never sees the observer's reward; the exact observer scores the test games "
           f"(3 seeds x 20 games pooled; one training run per reward serves both tasks). "
           "Welch's p against random actions and against the belief agent (the reproduction "
           "of record's games), actions to 95% of the target entropy (24 if a game times out),"
           " bits after the first 1, 2 and 3 actions, target against mismatched bits.", "",
           "| task | policy | actions to 95% (seeds) | p vs random | p vs belief | bits after "
           "1, 2, 3 | target bits | mismatched bits | p target vs mismatched |",
           "|---|---|---|---|---|---|---|---|---|"]
    for task, agents in result["tasks"].items():
        for name, a in agents.items():
            b = a["bits_after"]
            seeds = ", ".join(f"{x:.2f}" for x in a["per_seed"])
            out.append(f"| {task} | {LABELS[name]} | {_ms(a['done_step'])} ({seeds}) | "
                       f"{_p(a['vs_random']) if 'vs_random' in a else '-'} | "
                       f"{_p(a['vs_belief']) if 'vs_belief' in a else '-'} | "
                       f"{b['1']:.2f}, {b['2']:.2f}, {b['3']:.2f} | {_ms(a['target_bits'])} | "
                       f"{_ms(a['mismatched_bits'])} | {_p(a['target_vs_mismatched'])} |")
    beat = {n: all(result["tasks"][t][n]["done_step"]["mean"]
                   < result["tasks"][t]["random"]["done_step"]["mean"]
                   and result["tasks"][t][n]["vs_random"]["p"] < ALPHA for t in result["tasks"])
            for n in next(iter(result["tasks"].values())) if n not in ("random", "belief")}
    winners = [LABELS[n] for n, ok in beat.items() if ok]
    out += ["", f"Beats random on both tasks at p < {ALPHA}: "
            + (", ".join(winners) if winners else "none") + ".", "",
            f"{h}# Reward fidelity", "",
            "Random actions on the 20 test conditions with each run's predictor watching "
            "(3 seeds pooled): per action, the correlation of each intrinsic reward with the "
            "exact observer's target and mismatched rewards (bits).", "",
            "| task | predictor of | intrinsic reward | target: Pearson | Spearman | "
            "mismatched: Pearson | Spearman | actions |", "|---|---|---|---|---|---|---|---|"]
    for task, by_run in result["fidelity"].items():
        for run, by_reward in by_run.items():
            for reward, c in by_reward.items():
                t, m = c["target_bits"], c["mismatched_bits"]
                out.append(f"| {task} | {LABELS[run]} agent | {LABELS[reward]} | "
                           f"{t['pearson']:.2f} | {t['spearman']:.2f} | {m['pearson']:.2f} | "
                           f"{m['spearman']:.2f} | {t['actions']} |")
    cost = result.get("preplay_cost", {})
    if cost:
        out += ["", f"{h}# Preplay's cost per decision", "",
                "Test game 0 after its passive window, one game, medians of jitted calls in "
                "one process: the agent's greedy choice, preplay (its N best actions scored by "
                "the predictor's expected learning progress) and the EIG planner's scoring.",
                "", "| task | greedy | preplay (N) | planner (K, C) | planner / preplay |",
                "|---|---|---|---|---|"]
        for task, c in cost.items():
            out.append(f"| {task} | {c['greedy_s'] * 1e3:.2f} ms | {c['preplay_s'] * 1e3:.1f} ms "
                       f"({c['proposals']}) | {c['planner_s']:.2f} s ({c['planner_top_k']}, "
                       f"{c['planner_candidates']}) | {c['planner_over_preplay']:.0f}x |")
    return "\n".join(out) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.curiosity",
                                 description="Train, play and score the curiosity agents.")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--preplay", type=int, default=PREPLAY_PROPOSALS,
                    help="proposals of the preplay games (0: none)")
    ap.add_argument("--belief", type=Path, default=BELIEF_GAMES,
                    help="folder of the belief agent's games: <task>_belief/seed_<s>/eval.jsonl")
    ap.add_argument("--no-train", action="store_true", help="score the runs in --out as they are")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    runs.check_writable(ap, args.out)
    if args.episodes < 1 or args.seeds < 1 or args.jobs < 1 or args.preplay < 0:
        ap.error("--episodes, --seeds and --jobs must be >= 1, --preplay >= 0")
    t0 = time.perf_counter()
    work = [(reward_job, (args.out, r, args.episodes, args.seeds, args.preplay,
                          not args.no_train)) for r in REWARDS]
    work += [(random_job, (args.out, t, args.seeds)) for t in TARGETS]
    if args.preplay:
        work += [(cost_job, (args.out, t, args.preplay)) for t in TARGETS]
    timings = run_pool(work, args.jobs, "curiosity", not args.no_progress,
                       str((args.out / "jax_cache").absolute()))
    result = summarize(args.out, args.seeds, args.belief, args.preplay)
    result.update(command="python -m experiments.curiosity " + " ".join(
        sys.argv[1:] if argv is None else argv), wall_s=round(time.perf_counter() - t0, 1),
        timings=sorted(timings, key=lambda r: r["job"]))
    runs.atomic_write_text(args.out / "curiosity.json", json.dumps(result, indent=1))
    runs.atomic_write_text(args.out / "curiosity.md", markdown(result))
    print(json.dumps(dict(out=str(args.out), wall_s=result["wall_s"])))
    print(markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
