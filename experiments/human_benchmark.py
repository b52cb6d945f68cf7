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
``experiments.train_mouse`` in this world: ``--hypotheses bramley2018``, or its subset
``bramley2018:small:F`` to train on; a Q-network's greedy
policy, or the mouse PPO's), each named by its model and pooled over the runs given, one
seed each. ``--resume`` keeps the games already in ``DIR/games.jsonl`` and plays the rest.
Writes ``DIR/games.jsonl`` (one row per game, written as each agent
finishes), ``DIR/logs/<agent>_<question>/seed_<k>/games.npz`` (each group's games frame by
frame as ``physim.gamelog.GameLog`` objects, world ``bramley2018``, for
``python -m experiments.strategies --run DIR/logs``), ``DIR/human_benchmark.json`` (the
table), ``DIR/human_benchmark.md`` and ``DIR/human_benchmark.png``. With ``--resume`` a group
of this call's agents and runs whose rows are there but whose logs are not is played again
(the same seed gives the same games; the line it prints says by how much the new rows differ
from the old) and its rows replaced.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import shutil
import time
from pathlib import Path
from typing import Optional

import jax
import jax.numpy as jnp
import numpy as np

from agents.evaluation import random_policy
from agents.mouse.evaluation import random_mouse_policy
from agents.mouse.scripted import scripted_mouse_policy
from agents.planning.planner import eig_policy
from experiments import runs
from physim import bramley
from physim import observer as O
from physim.conditions import named_world
from physim.gamelog import save_logs
from physim.mouse import clean_action

AGENTS = ("random", "planner", "scripted", "mouse_random")
RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results" / "humans"
"""The benchmark of record (docs/humans.md), which ``experiments.reproduce --humans`` reads."""
QUESTIONS = ("mass", "force")
SECONDS = (5, 10, 30)
PASSIVE_FRAMES = 40


def _kind(agent: str) -> str:
    return "mouse" if agent in ("scripted", "mouse_random", "mouse_ppo") else "discrete"


@functools.lru_cache(maxsize=16)
def _play_fn(env, act, n_steps: int, mouse: bool):
    space = O.space_arrays(env.space)

    @jax.jit
    def benchmark_games(params, key, conditions, target_index):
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
                held = nxt.info["held"]
            else:
                a = act(params, sub, s)
                nxt = jax.vmap(env_t.step)(s, a)
                held = a % 5
            lm, lf = marg(nxt)
            return (nxt, k), (nxt.reward, nxt.metrics["mismatched_bits"], lm, lf, a, held)

        lm0, lf0 = marg(state)
        _, (target, mismatched, lm, lf, actions, held) = jax.lax.scan(
            body, (state, key), None, length=n_steps)
        lm = jnp.concatenate([lm0[None], lm], 0)
        lf = jnp.concatenate([lf0[None], lf], 0)
        # [S, N] -> [N, S]; [S + 1, N, 3] -> [N, S + 1, 3]; actions [S, N(, 3)] -> [N, S(, 3)]
        return (target.T, mismatched.T, jnp.swapaxes(lm, 0, 1), jnp.swapaxes(lf, 0, 1),
                jnp.swapaxes(actions, 0, 1), held.T)

    return benchmark_games


@functools.lru_cache(maxsize=None)
def _env(kind: str, target: str, obs: str = ""):
    obs = obs or ("frames+belief" if kind == "mouse" else "frames")
    return bramley.make_env(target, "test", kind=kind, observation=obs)


def load_run(run_dir):
    """(agent name, kind, observation, Policy or MousePolicy, seed) of a trained run on
    hypotheses=bramley2018 (SystemExit naming the problem otherwise)."""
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
    if named_world(cfg.hypotheses) != bramley.WORLD:
        raise SystemExit(f"--run {d}: trained on hypotheses={cfg.hypotheses!r}; the benchmark "
                         f"needs runs trained in its world, with hypotheses={bramley.NAME} "
                         f"or {bramley.SMALL_PREFIX}F")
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
    key_env.reset_to(0)  # the start states' reset table, built outside the trace below
    out = _play_fn(key_env, pol.act, n_steps, kind == "mouse")(
        pol.params, jax.random.PRNGKey(seed), jnp.asarray(conditions), env.target_index
        if kind != "mouse" else jnp.int32(0))
    tb, mb, lm, lf, actions, held = (np.asarray(x) for x in out)
    cs = env.conditions
    return dict(target_bits=tb, mismatched_bits=mb, log_mass=lm, log_force=lf,
                frames=PASSIVE_FRAMES + step_frames * np.arange(n_steps + 1),
                truth_mass=np.asarray(cs.mass_index[:n_games]),
                truth_force=np.asarray(bramley.ab_force_index(cs.force_index[:n_games])),
                actions=actions, held=held, kind=kind, env=env)


def game_logs(agent: str, target: str, seed: int, games: dict) -> list:
    """The games of :func:`play_agent` as frame logs (``physim.gamelog.GameLog``, world
    ``bramley2018``, task ``target``, player ``agent``, ``meta["seed"]``), their controls replayed
    through the preset's physics by ``experiments.gamelogs`` (the whole 1,800 frames; each
    step's rewards in ``meta["segments"]``), for the strategy classifier."""
    from experiments import gamelogs

    n, steps = games["target_bits"].shape
    arrays = dict(actions=games["actions"], held=games["held"],
                  target_bits=games["target_bits"], mismatched_bits=games["mismatched_bits"],
                  done_step=np.full(n, steps, np.int32))
    meta = dict(seed=int(seed), split="test", source="human_benchmark")
    make = gamelogs.mouse_logs if games["kind"] == "mouse" else gamelogs.discrete_logs
    return make(games["env"], arrays, np.arange(n), agent, meta, world=bramley.NAME)


def log_path(out: str, agent: str, question: str, seed: int) -> str:
    """Where a group's frame logs go: ``OUT/logs/<agent>_<question>/seed_<k>/games.npz``."""
    return os.path.join(out, "logs", f"{agent}_{question}", f"seed_{seed}", "games.npz")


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
                mismatched_bits_30s=float(np.mean([r["mismatched_bits_30s"] for r in rs])),
                curves=curves(rs))
        table[q] = entry
    return table


def curves(rows: list) -> dict:
    """The mean over games ``rows`` (one agent's, one question) of the MAP answer's accuracy
    and the target bits after the passive window and each step: ``time_s`` (seconds into the
    trial), ``accuracy``, ``bits`` (lists, 4 decimals)."""
    n = len(rows[0]["bits_over_time"])
    if any(len(r["bits_over_time"]) != n for r in rows):
        raise ValueError("curves: the games have different numbers of steps")
    step = 10 if n > bramley.N_ACTIONS + 1 else 40
    t = (PASSIVE_FRAMES + step * np.arange(n)) / 60.0
    return dict(time_s=[round(float(x), 4) for x in t],
                accuracy=[round(float(x), 4) for x in
                          np.mean([r["correct_over_time"] for r in rows], 0)],
                bits=[round(float(x), 4) for x in np.mean([r["bits_over_time"] for r in rows], 0)])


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


def figure(table: dict, path: str, people_bits: Optional[dict] = None) -> None:
    """Accuracy of the MAP answer (top) and target bits (bottom) over the trial, per question
    (columns): each agent's mean curve (``table[q]["agents"][a]["curves"]``; for a table
    without curves, its accuracy at 30 s and bits at 5, 10 and 30 s as points), the people's
    accuracy at 30 s (dashed) and chance; ``people_bits`` {question: (time_s, bits)} adds a
    people's bits curve (the recorded Exp 1 trials scored by the observer). Written
    atomically to ``path`` (a PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    agents = sorted({a for q in QUESTIONS for a in table[q]["agents"]})
    colour = {a: f"C{i}" for i, a in enumerate(agents)}  # one colour per agent in every panel
    for col, q in enumerate(QUESTIONS):
        for agent, a in table[q]["agents"].items():
            c = a.get("curves")
            if c:
                axes[0, col].plot(c["time_s"], c["accuracy"], label=agent, color=colour[agent])
                axes[1, col].plot(c["time_s"], c["bits"], label=agent, color=colour[agent])
            else:  # a table written without curves: its own points
                axes[0, col].plot([30.0], [a["accuracy"]], "o", label=agent, color=colour[agent])
                axes[1, col].plot([5.0, 10.0, 30.0], [a["bits_5s"], a["bits_10s"], a["bits_30s"]],
                                  "o-", label=agent, color=colour[agent])
        axes[0, col].axhline(table[q]["people"]["accuracy"], color="k", ls="--",
                             label="people's answers (Exp 2)")
        axes[0, col].axhline(1 / 3, color="grey", ls=":", label="chance")
        if people_bits and q in people_bits:
            t, b = people_bits[q]
            axes[1, col].plot(t, b, color="k", ls="--", label="people's play (Exp 1, recorded)")
        axes[1, col].axhline(math.log2(3), color="grey", ls=":", lw=0.8)
        axes[0, col].set_title(f"{q} question")
        axes[0, col].set_ylabel("accuracy of the MAP answer")
        axes[1, col].set_ylabel("target bits")
        axes[1, col].set_xlabel("seconds into the trial")
    for ax in axes.ravel():
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path + ".tmp.png", dpi=100)
    plt.close(fig)
    os.replace(path + ".tmp.png", path)


def people_curves(windows_csv, seconds: float = 30.0) -> dict:
    """{question: dict(time_s, bits, games)}: the mean over games of the target bits (the
    question's entropy drop since frame 0) in a ``score_humans`` windows table (the recorded
    Exp 1 trials scored by the observer, people's own play), up to ``seconds``."""
    import pandas as pd

    df = pd.read_csv(windows_csv)
    need = {"game", "time_s"} | {f"{q}_entropy" for q in QUESTIONS}
    if not need <= set(df.columns):
        raise ValueError(f"{windows_csv}: not a score_humans windows table (missing "
                         f"{sorted(need - set(df.columns))})")
    out = {}
    for q in QUESTIONS:
        per = []
        for _, d in df.groupby("game", sort=False):
            d = d[d.time_s <= seconds + 1e-9]
            ent = d[f"{q}_entropy"].to_numpy(float)
            per.append((d.time_s.to_numpy(float), ent[0] - ent))
        n = min(len(t) for t, _ in per)
        out[q] = dict(time_s=[round(float(x), 4) for x in per[0][0][:n]],
                      bits=[round(float(x), 4) for x in np.mean([b[:n] for _, b in per], 0)],
                      games=len(per))
    return out


def reproduce_stage(out, source=None) -> dict:
    """The human benchmark's section of ``experiments.reproduce``: reads a benchmark's
    results (``source``/human_benchmark.json, default the benchmark of record in
    docs/results/humans) rather than playing its hours of games, draws
    ``out/humans/human_benchmark.png`` (accuracy and bits over the trial, people against each
    agent, per question; :func:`figure`) and returns the table (without its curves) for stats.json."""
    source = Path(source) if source else RESULTS
    path = source / "human_benchmark.json"
    if not path.exists():
        raise FileNotFoundError(f"no human_benchmark.json in {source} (python -m "
                                "experiments.human_benchmark --out DIR writes one)")
    bench = json.loads(path.read_text())
    table = bench.get("table", {})
    if set(table) != set(QUESTIONS):
        raise ValueError(f"{path}: not a human benchmark table with both questions "
                         "(rerun python -m experiments.human_benchmark --resume)")
    folder = Path(out) / "humans"
    folder.mkdir(parents=True, exist_ok=True)
    people = bench.get("people_recorded")
    figure(table, str(folder / "human_benchmark.png"),
           {q: (c["time_s"], c["bits"]) for q, c in people.items()} if people else None)
    runs.atomic_write_text(folder / "human_benchmark.json", json.dumps(bench, indent=1))
    slim = {q: dict(people=e["people"], agents={a: {k: v for k, v in d.items() if k != "curves"}
                                                for a, d in e["agents"].items()})
            for q, e in table.items()}
    return dict(source=str(source), games=bench.get("games"), table=slim,
                people_recorded={q: dict(games=c["games"], bits_30s=c["bits"][-1])
                                 for q, c in people.items()} if people else None)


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
    _write_rows(path, kept)
    return kept


def _write_rows(path, rows) -> None:
    """``path`` (a games.jsonl) holding ``rows``, written atomically."""
    runs.atomic_write_text(path, "".join(json.dumps(r) + "\n" for r in rows))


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
    ap.add_argument("--people-windows", metavar="WINDOWS.csv",
                    help="score_humans' windows table of recorded trials: their bits over "
                         "time join the figure (kept in the table on a later --resume)")
    args = ap.parse_args(argv)
    agents = [a for a in args.agents.split(",") if a]
    bad = [a for a in agents if a not in AGENTS]
    if bad:
        ap.error(f"unknown agents {bad}: expected some of {','.join(AGENTS)}")
    if not 1 <= args.games <= 90:
        ap.error("--games must be in 1..90")
    if args.seeds < 1:
        ap.error("--seeds must be >= 1")
    if args.people_windows and not os.path.exists(args.people_windows):
        ap.error(f"--people-windows: no such file {args.people_windows}")
    trained = [load_run(d) for d in args.run]
    os.makedirs(args.out, exist_ok=True)
    trials = bramley.conditions("test")
    jsonl = os.path.join(args.out, "games.jsonl")
    rows = read_rows(jsonl) if args.resume else []
    if not args.resume:
        open(jsonl, "w").close()
        shutil.rmtree(os.path.join(args.out, "logs"), ignore_errors=True)
    jobs = [(agent, q, seed, None) for agent in agents for q in QUESTIONS
            for seed in (range(args.seeds) if agent in ("random", "mouse_random") else (0,))]
    # a trained run plays the question it learned
    jobs += [(agent, task, seed, (kind, obs, policy))
             for agent, kind, obs, policy, seed, task in trained]
    # a group is done when its rows and its frame logs are both there; one of this call's
    # groups that lacks its logs is played again and its rows replaced once it is
    group = lambda r: (r["agent"], r["question"], r["seed"])  # noqa: E731
    done = {group(r) for r in rows}
    for agent, q, seed, run in jobs:
        key = (agent, q, seed)
        if key in done and os.path.exists(log_path(args.out, agent, q, seed)):
            continue
        t0 = time.time()
        games = play_agent(agent, q, seed, args.games, args.planner_top_k,
                           args.planner_candidates, run=run)
        new = game_rows(agent, q, seed, games, trials.participant, trials.world_id)
        save_logs(log_path(args.out, agent, q, seed), game_logs(agent, q, seed, games))
        before = [r for r in rows if group(r) == key]
        if before:
            rows = [r for r in rows if group(r) != key] + new
            _write_rows(jsonl, rows)
        else:
            rows.extend(new)
            with open(jsonl, "a") as f:
                for r in new:
                    f.write(json.dumps(r) + "\n")
        line = dict(agent=agent, question=q, seed=seed, games=len(new),
                    accuracy=float(np.mean([r["correct"] for r in new])),
                    seconds=round(time.time() - t0, 1))
        if before:  # played again for its logs: how far the new rows are from the old
            by_game = {r["game"]: r for r in before}
            line["replayed_max_bits_change"] = max(
                abs(a - b) for r in new if r["game"] in by_game
                for a, b in zip(r["bits_over_time"], by_game[r["game"]]["bits_over_time"]))
            line["replayed_answers_changed"] = sum(
                r["answer"] != by_game[r["game"]]["answer"] for r in new if r["game"] in by_game)
        print(json.dumps(line), flush=True)
    table = summarise(rows, max([r.get("n_games", args.games) for r in rows] + [args.games]))
    bench_json = os.path.join(args.out, "human_benchmark.json")
    people = people_curves(args.people_windows) if args.people_windows else None
    if people is None and args.resume and os.path.exists(bench_json):
        people = json.loads(open(bench_json).read()).get("people_recorded")
    bench = dict(games=args.games, seeds=args.seeds, planner_top_k=args.planner_top_k,
                 planner_candidates=args.planner_candidates, table=table,
                 **({"people_recorded": people} if people else {}))
    runs.atomic_write_text(bench_json, json.dumps(bench, indent=1))
    text = markdown(table)
    runs.atomic_write_text(os.path.join(args.out, "human_benchmark.md"), text)
    figure(table, os.path.join(args.out, "human_benchmark.png"),
           {q: (c["time_s"], c["bits"]) for q, c in people.items()} if people else None)
    print(text)


if __name__ == "__main__":
    main()
