"""Agents on the task people played in Bramley et al. (2018), Exp 2, beside the people.

    python -m experiments.human_benchmark --out DIR [--agents random,planner,scripted,mouse_random]
        [--seeds 3] [--games N] [--planner-top-k 2] [--planner-candidates 8] [--run RUN ...]

Every agent plays the 90 start states of the 10 test participants (P31-P40; ``--games N``
takes the first N) once per question ("mass": which of A and B is heavier; "force": how A
and B relate), in ``physim.bramley``'s world and 2,187-hypothesis space, for a whole 30-s
trial: the 40-frame passive window, then 44 discrete actions of 40 frames or 176 mouse
windows of 10 frames (1,800 frames), played past the environments' ``done``. The same
observer scores every game. Per agent and question it reports the accuracy of the
observer's MAP answer at 30 s (chance 1/3), the target bits after 5, 10 and 30 s, and the
mismatched bits at 30 s, beside the people's accuracy on the same trials
(``physim.bramley.answers``), with Fisher's exact test of each agent's accuracy against the
people's. (Exp 2 kept no frames, so the people's bits are not known; the three recorded Exp 1
trials are scored by ``experiments.score_humans``.)

Agents: ``random`` (uniform over the 645 actions; 3 seeds), ``planner`` (the greedy EIG
planner, ``agents.planning.planner``, deterministic), ``scripted`` (the scripted mouse
controller, ``agents.mouse.scripted``, deterministic) and ``mouse_random`` (uniform mouse
actions; 3 seeds). ``--run RUN ...`` adds trained runs (``experiments.train`` or
``experiments.train_mouse`` with ``--set hypotheses=bramley2018``; a Q-network's greedy
policy, or the mouse PPO's), each named by its model and pooled over the runs given, one
seed each. ``--resume`` keeps the games already in ``DIR/games.jsonl`` and plays the rest.
Writes ``DIR/games.jsonl`` (one row per game, written as each agent
finishes), ``DIR/human_benchmark.json`` (the table), ``DIR/human_benchmark.md`` and
``DIR/human_benchmark.png``.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from agents.evaluation import random_policy
from agents.mouse.evaluation import random_mouse_policy
from agents.mouse.scripted import scripted_mouse_policy
from agents.planning.planner import eig_policy
from physim import bramley
from physim import observer as O
from physim.mouse import clean_action

AGENTS = ("random", "planner", "scripted", "mouse_random")
QUESTIONS = ("mass", "force")
SECONDS = (5, 10, 30)
PASSIVE_FRAMES = 40


def _kind(agent: str) -> str:
    return "mouse" if agent in ("scripted", "mouse_random", "mouse_ppo") else "discrete"


@functools.lru_cache(maxsize=16)
def _play_fn(env, act, n_steps: int, mouse: bool):
    space = O.space_arrays(env.space)

    @jax.jit
    def run(params, key, conditions, target_index):
        # discrete: the target is traced, so both questions play one program
        env_t = env if mouse else env.with_target_index(target_index)
        state = jax.vmap(env_t.reset_to)(conditions)

        def marg(s):
            lm, lf = O.space_marginals(s.info["log_posterior"], space)
            return lm, lf

        def body(carry, _):
            s, k = carry
            k, sub = jax.random.split(k)
            if mouse:
                a = clean_action(act(params, sub, s.obs))
                nxt = jax.vmap(env_t.step)(s, a)
            else:
                nxt = jax.vmap(env_t.step)(s, act(params, sub, s))
            lm, lf = marg(nxt)
            return (nxt, k), (nxt.reward, nxt.metrics["mismatched_bits"], lm, lf)

        lm0, lf0 = marg(state)
        _, (target, mismatched, lm, lf) = jax.lax.scan(body, (state, key), None, length=n_steps)
        lm = jnp.concatenate([lm0[None], lm], 0)
        lf = jnp.concatenate([lf0[None], lf], 0)
        # [S, N] -> [N, S]; [S + 1, N, 3] -> [N, S + 1, 3]
        return (target.T, mismatched.T, jnp.swapaxes(lm, 0, 1), jnp.swapaxes(lf, 0, 1))

    return run


@functools.lru_cache(maxsize=None)
def _env(kind: str, target: str, obs: str = ""):
    obs = obs or ("frames+belief" if kind == "mouse" else "frames")
    return bramley.make_env(target, "test", kind=kind, observation=obs)


def load_run(run_dir):
    """(agent name, kind, observation, Policy or MousePolicy, seed) of a trained run on
    hypotheses=bramley2018 (SystemExit naming the problem otherwise)."""
    from pathlib import Path

    from agents.mouse import ppo as mouse_ppo
    from agents.mouse.evaluation import brax_policy
    from experiments.evaluate import load_policy

    d = Path(run_dir)
    if not (d / "config.json").exists():
        raise SystemExit(f"--run: no run in {d} (config.json missing)")
    if mouse_ppo.is_mouse_run(d):
        cfg, pol = mouse_ppo.load_policy(d)
        agent, kind, obs, policy = "mouse_ppo", "mouse", cfg.observation, brax_policy(pol)
    else:
        cfg, policy = load_policy(d)
        agent, kind, obs = cfg.model, "discrete", (
            "frames+belief" if cfg.model == "belief" else "frames")
    if cfg.hypotheses != bramley.NAME:
        raise SystemExit(f"--run {d}: trained on hypotheses={cfg.hypotheses!r}; the benchmark "
                         f"needs runs trained with --set hypotheses={bramley.NAME}")
    return agent, kind, obs, policy, int(getattr(cfg, "seed", 0)), cfg.task


def _policy(agent: str, env, top_k: int, candidates: int, target: str):
    if agent == "random":
        return random_policy()
    if agent == "planner":
        return eig_policy(env, top_k=top_k, n_candidates=candidates)
    if agent == "scripted":
        return scripted_mouse_policy(task=target)
    if agent == "mouse_random":
        return random_mouse_policy()
    raise ValueError(f"unknown agent {agent!r}: expected one of {AGENTS}")


def play_agent(agent: str, target: str, seed: int, n_games: int, top_k: int = 2,
               candidates: int = 8, run=None) -> dict:
    """One agent's games on one question: numpy arrays target_bits / mismatched_bits [N, S]
    (per step), log_mass / log_force [N, S + 1, 3] (the question marginals after the passive
    window and each step), frames [S + 1] (the frame each row stands at), truth_mass /
    truth_force int [N] (the true answers)."""
    if run is not None:  # (kind, observation, policy) of a trained run
        kind, obs, pol = run
    else:
        kind, obs, pol = _kind(agent), "", None
    env = _env(kind, target if kind == "mouse" else "mass", obs)
    if kind == "discrete":
        env = env.with_target(target)  # the same program_key: one program for both questions
    n_steps = bramley.N_WINDOWS if kind == "mouse" else bramley.N_ACTIONS
    step_frames = 10 if kind == "mouse" else 40
    pol = pol or _policy(agent, env, top_k, candidates, target)
    conditions = np.arange(n_games, dtype=np.int32)
    key_env = env if kind == "mouse" else env.program_key
    out = _play_fn(key_env, pol.act, n_steps, kind == "mouse")(
        pol.params, jax.random.PRNGKey(seed), jnp.asarray(conditions), env.target_index
        if kind != "mouse" else jnp.int32(0))
    tb, mb, lm, lf = (np.asarray(x) for x in out)
    cs = env.conditions
    return dict(target_bits=tb, mismatched_bits=mb, log_mass=lm, log_force=lf,
                frames=PASSIVE_FRAMES + step_frames * np.arange(n_steps + 1),
                truth_mass=np.asarray(cs.mass_index[:n_games]),
                truth_force=np.asarray(bramley.ab_force_index(cs.force_index[:n_games])))


def _row_at(frames: np.ndarray, seconds: float) -> int:
    """The last row standing at or before ``seconds`` into the trial."""
    return int(np.flatnonzero(frames <= round(seconds * 60))[-1])


def game_rows(agent: str, target: str, seed: int, games: dict, participants, worlds) -> list:
    """JSON-ready rows, one per game."""
    rows = []
    lm_key = "log_mass" if target == "mass" else "log_force"
    truth = games["truth_mass" if target == "mass" else "truth_force"]
    for i in range(len(truth)):
        lq = games[lm_key][i]
        ent = -np.sum(np.exp(lq) * lq, -1) / math.log(2)
        bits = ent[0] - ent
        row = dict(agent=agent, question=target, seed=seed, game=i, n_games=len(truth),
                   participant=str(participants[i]), world_id=int(worlds[i]),
                   truth=bramley.QUESTIONS[target][int(truth[i])],
                   answer=bramley.QUESTIONS[target][int(np.argmax(lq[-1]))],
                   p_truth=float(np.exp(lq[-1, truth[i]])),
                   mismatched_bits_30s=float(np.sum(games["mismatched_bits"][i])))
        row["correct"] = int(row["answer"] == row["truth"])
        for s in SECONDS:
            row[f"bits_{s}s"] = float(bits[_row_at(games["frames"], s)])
        row["bits_over_time"] = [round(float(b), 5) for b in bits]
        row["correct_over_time"] = [int(c) for c in np.argmax(lq, -1) == truth[i]]
        rows.append(row)
    return rows


def people_rows(n_games: int = 90, trials=None) -> dict:
    """{question: list of (participant, world_id, correct)} of the test participants' trials:
    those of the first ``n_games`` start states, or of the (participant, world_id) pairs in
    ``trials``."""
    states = bramley.conditions("test")
    keep = set(trials) if trials is not None else set(
        zip(states.participant[:n_games], states.world_id[:n_games]))
    out = {q: [] for q in QUESTIONS}
    for a in bramley.answers():
        if not a["practice"] and (a["participant"], a["world_id"]) in keep:
            out[a["question"]].append((a["participant"], a["world_id"], a["correct"]))
    return out


def summarise(rows: list, n_games: int = 90) -> dict:
    """Per question: the people's accuracy on the first ``n_games`` trials and, per agent,
    its accuracy, bits, and Fisher's exact test against the people's answers on the trials
    that agent played (``people_accuracy``)."""
    from scipy.stats import fisher_exact

    people = people_rows(n_games)
    table = {}
    for q in QUESTIONS:
        p_ok = sum(c for _, _, c in people[q])
        p_n = len(people[q])
        entry = dict(people=dict(n=p_n, accuracy=p_ok / p_n if p_n else float("nan")), agents={})
        for agent in sorted({r["agent"] for r in rows if r["question"] == q}):
            rs = [r for r in rows if r["question"] == q and r["agent"] == agent]
            ok = sum(r["correct"] for r in rs)
            same = people_rows(trials={(r["participant"], r["world_id"]) for r in rs})[q]
            s_ok = sum(c for _, _, c in same)
            _, p = fisher_exact([[ok, len(rs) - ok], [s_ok, len(same) - s_ok]])
            entry["agents"][agent] = dict(
                n=len(rs), seeds=len({r["seed"] for r in rs}), accuracy=ok / len(rs),
                people_n=len(same), people_accuracy=s_ok / len(same) if same else float("nan"),
                fisher_p_vs_people=float(p),
                **{f"bits_{s}s": float(np.mean([r[f"bits_{s}s"] for r in rs])) for s in SECONDS},
                mismatched_bits_30s=float(np.mean([r["mismatched_bits_30s"] for r in rs])))
        table[q] = entry
    return table


def markdown(table: dict) -> str:
    lines = ["| question | player | games | accuracy at 30 s | people on the same trials | "
             "Fisher p | bits at 5 s | 10 s | 30 s | mismatched bits at 30 s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for q, e in table.items():
        lines.append(f"| {q} | people (test participants) | {e['people']['n']} | "
                     f"{e['people']['accuracy']:.2f} | | | | | | |")
        for agent, a in e["agents"].items():
            lines.append(f"| {q} | {agent} | {a['n']} | {a['accuracy']:.2f} | "
                         f"{a['people_accuracy']:.2f} ({a['people_n']}) | "
                         f"{a['fisher_p_vs_people']:.3g} | {a['bits_5s']:.2f} | "
                         f"{a['bits_10s']:.2f} | {a['bits_30s']:.2f} | "
                         f"{a['mismatched_bits_30s']:.2f} |")
    return "\n".join(lines) + "\n"


def figure(rows: list, table: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    agents = sorted({a for q in QUESTIONS for a in table[q]["agents"]})
    colour = {a: f"C{i}" for i, a in enumerate(agents)}  # one colour per agent in every panel
    for col, q in enumerate(QUESTIONS):
        for agent in table[q]["agents"]:
            rs = [r for r in rows if r["question"] == q and r["agent"] == agent]
            step = 10 if len(rs[0]["bits_over_time"]) > bramley.N_ACTIONS + 1 else 40
            t = (PASSIVE_FRAMES + step * np.arange(len(rs[0]["bits_over_time"]))) / 60.0
            axes[0, col].plot(t, np.mean([r["correct_over_time"] for r in rs], 0), label=agent,
                              color=colour[agent])
            axes[1, col].plot(t, np.mean([r["bits_over_time"] for r in rs], 0), label=agent,
                              color=colour[agent])
        axes[0, col].axhline(table[q]["people"]["accuracy"], color="k", ls="--",
                             label="people at 30 s")
        axes[0, col].axhline(1 / 3, color="grey", ls=":", label="chance")
        axes[0, col].set_title(f"{q} question")
        axes[0, col].set_ylabel("accuracy of the MAP answer")
        axes[1, col].set_ylabel("target bits")
        axes[1, col].set_xlabel("seconds into the trial")
    for ax in axes[0]:
        ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path + ".tmp.png", dpi=100)
    plt.close(fig)
    os.replace(path + ".tmp.png", path)


def read_rows(path) -> list:
    """The whole (agent, question, seed) groups of a games.jsonl: a group cut short by a
    crash (fewer rows than its ``n_games``) is dropped, to be played again."""
    if not os.path.exists(path):
        return []
    rows = []
    with open(path) as f:
        for line in f:
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                break  # a line cut short by a crash
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["agent"], r["question"], r["seed"]), []).append(r)
    kept = [r for g in groups.values() if len(g) == g[0].get("n_games", -1) for r in g]
    with open(path + ".tmp", "w") as f:
        for r in kept:
            f.write(json.dumps(r) + "\n")
    os.replace(path + ".tmp", path)
    return kept


def _write_json(path, obj):
    with open(path + ".tmp", "w") as f:
        json.dump(obj, f, indent=1)
    os.replace(path + ".tmp", path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--agents", default=",".join(AGENTS))
    ap.add_argument("--seeds", type=int, default=3, help="seeds of the random agents")
    ap.add_argument("--games", type=int, default=90, help="the first N of the 90 test states")
    ap.add_argument("--planner-top-k", type=int, default=2)
    ap.add_argument("--planner-candidates", type=int, default=8)
    ap.add_argument("--run", nargs="*", default=[], metavar="RUN",
                    help="trained runs on hypotheses=bramley2018 to add")
    ap.add_argument("--resume", action="store_true",
                    help="keep DIR/games.jsonl's games and play only what it lacks")
    args = ap.parse_args(argv)
    agents = [a for a in args.agents.split(",") if a]
    bad = [a for a in agents if a not in AGENTS]
    if bad:
        ap.error(f"unknown agents {bad}: expected some of {','.join(AGENTS)}")
    if not 1 <= args.games <= 90:
        ap.error("--games must be in 1..90")
    if args.seeds < 1:
        ap.error("--seeds must be >= 1")
    runs = [load_run(d) for d in args.run]
    os.makedirs(args.out, exist_ok=True)
    trials = bramley.conditions("test")
    jsonl = os.path.join(args.out, "games.jsonl")
    rows = read_rows(jsonl) if args.resume else []
    if not args.resume:
        open(jsonl, "w").close()
    done = {(r["agent"], r["question"], r["seed"]) for r in rows}
    jobs = [(agent, q, seed, None) for agent in agents for q in QUESTIONS
            for seed in (range(args.seeds) if agent in ("random", "mouse_random") else (0,))]
    # a trained run plays the question it learned
    jobs += [(agent, task, seed, (kind, obs, policy))
             for agent, kind, obs, policy, seed, task in runs]
    for agent, q, seed, run in jobs:
        if (agent, q, seed) in done:
            continue
        t0 = time.time()
        games = play_agent(agent, q, seed, args.games, args.planner_top_k,
                           args.planner_candidates, run=run)
        new = game_rows(agent, q, seed, games, trials.participant, trials.world_id)
        rows.extend(new)
        with open(jsonl, "a") as f:
            for r in new:
                f.write(json.dumps(r) + "\n")
        print(json.dumps(dict(agent=agent, question=q, seed=seed, games=len(new),
                              accuracy=float(np.mean([r["correct"] for r in new])),
                              seconds=round(time.time() - t0, 1))), flush=True)
    table = summarise(rows, max([r.get("n_games", args.games) for r in rows] + [args.games]))
    _write_json(os.path.join(args.out, "human_benchmark.json"),
                dict(games=args.games, seeds=args.seeds, planner_top_k=args.planner_top_k,
                     planner_candidates=args.planner_candidates, table=table))
    text = markdown(table)
    with open(os.path.join(args.out, "human_benchmark.md.tmp"), "w") as f:
        f.write(text)
    os.replace(os.path.join(args.out, "human_benchmark.md.tmp"),
               os.path.join(args.out, "human_benchmark.md"))
    figure(rows, table, os.path.join(args.out, "human_benchmark.png"))
    print(text)


if __name__ == "__main__":
    main()
