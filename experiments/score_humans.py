"""Score recorded games with the Bayesian observer: what each player's own frames revealed.

    python -m experiments.score_humans --import-bramley FILE.json --truth FILE.csv --out DIR
    python -m experiments.score_humans --import FILE.csv --out DIR      (docs/humans.md schema)
    python -m experiments.score_humans --logs GAMES.npz --out DIR       (physim game logs)
    python -m experiments.score_humans --db runs/lab.sqlite --out DIR   (the lab's trials)

Every game is scored over its *recorded* frames (``physim.recorded``) in its world preset's
hypothesis space: the reference 1,024 hypotheses for ``paper``, the 2,187 of
``physim.bramley`` for ``bramley2018``. Writes, atomically:

* ``DIR/trials.csv`` (and ``trials.parquet``): one row per game (columns in
  :data:`TRIAL_COLUMNS`, documented in docs/humans.md);
* ``DIR/windows.csv`` (and ``windows.parquet``): one row per game and window: the entropy of
  each question's marginal and the probability of the true answer after that window;
* ``DIR/games.npz``: the games as read (physim.gamelog), for the strategy classifier;
* ``DIR/strategies.json``: the strategy classifier's mix (``physim.strategies``) per player
  kind (people, or the lab's bots by policy), world and question, beside the coders' shares
  of Exp 2 and with the total variation distance to them (:func:`strategy_lines`);
* ``DIR/report.md``: per world and question, the players' accuracy beside the observer's,
  and the strategy mix beside the coders';
  with ``--agents DIR ...``, also the players beside each agent: frames to 95% of the
  question's entropy and bits after 5, 10 and 30 s (:func:`agent_rows`).

``--agents`` takes agents' games: a run folder of ``experiments.train`` / ``train_mouse`` /
``evaluate`` (its ``config.json`` and ``eval.jsonl``: physim's world, discrete actions of 40
frames or mouse windows of 10), a ``reproduce`` output folder (every run and baseline in it),
or an ``experiments.human_benchmark`` folder (``games.jsonl``: the bramley2018 world).
"""

from __future__ import annotations

import argparse
import math
import os

import jax.numpy as jnp
import numpy as np

from physim import bramley, recorded
from physim.atomic_files import atomic_write, atomic_write_text
from physim import observer as O
from physim.gamelog import GameLog, load_logs, save_logs
from physim.gamelog_csv import read_csv_logs
from physim.hypotheses import HypothesisSpace
from physim.physics.config import WorldConfig

QUESTIONS = ("mass", "force")
SECONDS = (5, 10, 30)
_PER_QUESTION = ("truth", "map", "p_truth", "bits_end", "frames_to_95", "answer", "confidence",
                 "answer_correct", "answer_is_map") + tuple(f"bits_{s}s" for s in SECONDS)
TRIAL_COLUMNS = (("game", "player", "world", "task", "condition", "n_frames", "target_bits",
                  "mismatched_bits")
                 + tuple(f"{q}_{c}" for q in QUESTIONS for c in _PER_QUESTION))
WINDOW_COLUMNS = ("game", "frame", "time_s") + tuple(
    f"{q}_{c}" for q in QUESTIONS for c in ("entropy", "p_truth"))


class World:
    """A world preset's physics, hypotheses and question marginals."""

    def __init__(self, name: str, cfg: WorldConfig, space: HypothesisSpace):
        self.name, self.cfg, self.space = name, cfg, space

    def question_marginals(self, log_posterior):
        """{question: log marginal [..., K]} of log posteriors [..., H]: the observer's mass
        and force marginals (the force classes, e.g. Bramley's three A-B answers, where the
        space groups its force matrices)."""
        lm, lf = O.space_marginals(jnp.asarray(log_posterior), self.space)
        return {"mass": np.asarray(lm), "force": np.asarray(lf)}

    def truth_answers(self, log: GameLog) -> dict:
        """{question: index of the true answer} (-1 when the truth is outside the space)."""
        h = recorded.truth_index(self.space, log.masses, log.forces)
        if h < 0:
            return {"mass": -1, "force": -1}
        mi, fi = self.space.split_index(h)
        if self.name == bramley.NAME:
            return {"mass": int(mi), "force": int(bramley.ab_force_index(fi))}
        return {"mass": int(mi), "force": int(fi)}

    def answer_index(self, question: str, answer) -> int:
        """The index of a player's answer among the question's answers (-1 if not one)."""
        if answer is None or answer == "":
            return -1
        if self.name == bramley.NAME:
            words = bramley.QUESTIONS[question]
            return words.index(answer) if answer in words else -1
        if question == "mass":
            hit = np.flatnonzero(np.all(self.space.masses == np.asarray(answer, np.float32), 1))
        else:
            hit = np.flatnonzero(np.all(self.space.forces == bramley.force_matrix(answer),
                                        axis=(1, 2)))
        return int(hit[0]) if hit.size else -1

    def answer_label(self, question: str, index: int) -> str:
        """An answer as text: the question's word (bramley2018), or the mass vector / the six
        pair forces joined by spaces (paper: "1 2 3 1", "3 0 -3 0 0 3")."""
        if index < 0:
            return ""
        if self.name == bramley.NAME:
            return bramley.QUESTIONS[question][index]
        if question == "mass":
            return answer_text(self.space.masses[index])
        return answer_text([self.space.forces[index][i, j] for i, j in bramley.LF_PAIRS])


def answer_text(answer) -> str:
    """A player's answer as one string: a word as it is, numbers joined by spaces ("" for
    none)."""
    if answer is None:
        return ""
    if isinstance(answer, str):
        return answer
    return " ".join(f"{float(x):g}" for x in np.ravel(np.asarray(answer, np.float64)))


def _correct(world: World, question: str, answer, index: int, truth: int) -> float:
    """1.0 / 0.0: the player's answer is answer ``truth`` (an index; the truth, or the
    observer's MAP answer); NaN with no answer or no truth. An answer outside the space (a mass
    vector none of the hypotheses has) is compared as written."""
    if truth < 0 or answer is None or answer == "":
        return np.nan
    if index >= 0:
        return float(index == truth)
    return float(answer_text(answer) == world.answer_label(question, truth))


def world_preset(name: str) -> World:
    """The scorer's view of a world preset (ValueError for an unknown name)."""
    return World(name, *recorded.world_preset(name))


def score_game(world: World, cfg_obs: O.ObserverConfig, log: GameLog, game_id: str):
    """(trial row dict, list of window row dicts) of one game."""
    score = recorded.score_log(world.cfg, cfg_obs, world.space, log)
    marg = world.question_marginals(score.log_posterior)
    truth = world.truth_answers(log)
    answers = log.meta.get("answers", {}) or {}
    conf = log.meta.get("confidence", {}) or {}
    row = dict(game=game_id, player=log.player, world=log.world, task=log.task,
               condition=log.condition, n_frames=log.n_frames)
    windows = [dict(game=game_id, frame=int(f), time_s=float(f) / 60.0) for f in score.frames]
    bits_end = {}
    for q in QUESTIONS:
        lm = marg[q]  # [W + 1, K]
        ent = -np.sum(np.where(lm > -np.inf, np.exp(lm) * lm, 0.0), -1) / math.log(2)
        gained = ent[0] - ent
        t = truth[q]
        p_truth = np.exp(lm[:, t]) if t >= 0 else np.full(len(ent), np.nan)
        map_i = int(np.argmax(lm[-1]))
        reach = np.flatnonzero(gained >= 0.95 * ent[0])
        ans = world.answer_index(q, answers.get(q))
        row.update({f"{q}_truth": world.answer_label(q, t), f"{q}_map": world.answer_label(q, map_i),
                    f"{q}_p_truth": float(p_truth[-1]), f"{q}_bits_end": float(gained[-1]),
                    f"{q}_frames_to_95": int(score.frames[reach[0]]) if reach.size else np.nan,
                    f"{q}_answer": (world.answer_label(q, ans) if ans >= 0
                                    else answer_text(answers.get(q))),
                    f"{q}_confidence": conf.get(q, np.nan),
                    f"{q}_answer_correct": _correct(world, q, answers.get(q), ans, t),
                    f"{q}_answer_is_map": _correct(world, q, answers.get(q), ans, map_i)})
        for s in SECONDS:
            k = min(s * 60 // cfg_obs.resync_frames, len(gained) - 1)
            row[f"{q}_bits_{s}s"] = float(gained[k]) if s * 60 < log.n_frames else np.nan
        bits_end[q] = float(gained[-1])
        for w, win in enumerate(windows):
            win[f"{q}_entropy"] = float(ent[w])
            win[f"{q}_p_truth"] = float(p_truth[w])
    if log.task in QUESTIONS:
        other = "force" if log.task == "mass" else "mass"
        row["target_bits"], row["mismatched_bits"] = bits_end[log.task], bits_end[other]
    else:
        row["target_bits"] = row["mismatched_bits"] = np.nan
    return row, windows


def score_games(logs, cfg_obs: O.ObserverConfig = O.ObserverConfig(), game_ids=None):
    """(trial rows, window rows) of many games."""
    from tqdm import tqdm

    worlds = {}
    trials, windows = [], []
    ids = game_ids or [str(g.meta.get("game", i)) for i, g in enumerate(logs)]
    for gid, log in tqdm(list(zip(ids, logs)), desc="scoring", unit="game", leave=False):
        if log.world not in worlds:
            worlds[log.world] = world_preset(log.world)
        row, win = score_game(worlds[log.world], cfg_obs, log, gid)
        trials.append(row)
        windows.extend(win)
    return trials, windows


def _write_table(rows, columns, path_csv):
    import pandas as pd

    df = pd.DataFrame(rows, columns=list(columns))
    atomic_write(path_csv, lambda tmp: df.to_csv(tmp, index=False))
    atomic_write(path_csv[:-4] + ".parquet", lambda tmp: df.to_parquet(tmp, index=False))
    return df


def report_lines(trials) -> list[str]:
    """A markdown table: per world and question, the players' and the observer's accuracy."""
    import pandas as pd

    df = pd.DataFrame(trials, columns=list(TRIAL_COLUMNS))
    lines = ["| world | question | games | answered | player correct | observer MAP correct | "
             "player = observer | bits at end |", "|---|---|---|---|---|---|---|---|"]
    for world, d in df.groupby("world"):
        for q in QUESTIONS:
            asked = d[d.task.isin([q, "both"])]
            if asked.empty:
                continue
            answered = asked[f"{q}_answer_correct"].notna()
            obs_ok = (asked[f"{q}_map"].astype(str) == asked[f"{q}_truth"].astype(str)).mean()
            lines.append(
                f"| {world} | {q} | {len(asked)} | {int(answered.sum())} | "
                f"{asked[f'{q}_answer_correct'].mean():.2f} | {obs_ok:.2f} | "
                f"{asked[f'{q}_answer_is_map'].mean():.2f} | {asked[f'{q}_bits_end'].mean():.2f} |")
    return lines


def _bits_row(world, agent, question, bits, step, start=40):
    """A people-against-agents row of one game: its bits after each step, the steps being
    ``step`` frames long after ``start`` frames."""
    bits = np.asarray(bits, np.float64)
    frames = start + step * np.arange(len(bits))
    h0 = math.log2(3) if world == bramley.NAME else 5.0
    reach = np.flatnonzero(bits >= 0.95 * h0)
    row = dict(world=world, player=agent, question=question,
               frames_to_95=float(frames[reach[0]]) if reach.size else np.nan)
    for s in SECONDS:
        k = np.flatnonzero(frames <= s * 60)
        row[f"bits_{s}s"] = float(bits[k[-1]]) if k.size else 0.0
    return row


def agent_rows(folders) -> list[dict]:
    """One row per agent game (world, player, question, frames_to_95, bits_5s, bits_10s,
    bits_30s) from the folders of ``--agents`` (module docstring). A physim game that ended at
    95% keeps its bits from then on; frames count the 40-frame passive window."""
    import json
    from pathlib import Path

    rows = []
    for folder in map(Path, folders):
        bench = folder / "games.jsonl"
        if bench.exists():
            for line in bench.read_text().splitlines():
                g = json.loads(line)
                step = 10 if len(g["bits_over_time"]) > bramley.N_ACTIONS + 1 else 40
                rows.append(_bits_row(bramley.NAME, g["agent"], g["question"],
                                      g["bits_over_time"][1:], step, start=40 + step))
            continue
        runs = sorted(p.parent for p in folder.rglob("eval.jsonl"))
        if not runs:
            raise SystemExit(f"--agents: no games.jsonl or eval.jsonl under {folder}")
        for run in runs:
            search = run.name == "search"  # evaluate --search writes beside its run
            cfg_path = (run.parent if search else run) / "config.json"
            cfg = json.loads(cfg_path.read_text()) if cfg_path.exists() else {}
            # a baseline folder (reproduce's baselines/<task>_<policy>/seed_k) has no config
            task = cfg.get("task") or run.parent.name.split("_")[0]
            name = ("mouse_ppo" if "num_timesteps" in cfg else cfg.get("model")) or (
                run.parent.name.split("_", 1)[-1])
            name += "+search" if search else ""
            if task not in QUESTIONS:
                raise SystemExit(f"--agents: cannot tell the task of {run}")
            for line in (run / "eval.jsonl").read_text().splitlines():
                g = json.loads(line)
                mouse = "done_frame" in g
                bits = np.cumsum(g["target_bits"])
                # a game that stopped at 95% keeps its bits for the rest of the 30 s
                pad = (1800 - 40) // (10 if mouse else 40) - len(bits)
                bits = np.concatenate([bits, np.full(max(pad, 0), bits[-1] if len(bits) else 0.0)])
                rows.append(_bits_row("paper", name, task, bits, 10 if mouse else 40, start=50 if mouse else 80))
    return rows


def people_against_agents(trials, agents) -> list[str]:
    """A markdown table: per world and question, the scored players beside each agent."""
    import pandas as pd

    people = []
    for r in trials:
        for q in QUESTIONS:
            if r["task"] in (q, "both") and not np.isnan(r[f"{q}_bits_end"]):
                people.append(dict(world=r["world"], player="players (scored games)", question=q,
                                   frames_to_95=r[f"{q}_frames_to_95"],
                                   **{f"bits_{s}s": r[f"{q}_bits_{s}s"] for s in SECONDS}))
    df = pd.DataFrame(people + list(agents))
    lines = ["| world | question | player | games | reached 95% | median frames to 95% | "
             "bits at 5 s | 10 s | 30 s |", "|---|---|---|---|---|---|---|---|---|"]
    for (world, q, player), d in df.groupby(["world", "question", "player"], sort=True):
        reached = d.frames_to_95.notna()
        med = f"{d.frames_to_95[reached].median():.0f}" if reached.any() else ""
        lines.append(f"| {world} | {q} | {player} | {len(d)} | {reached.mean():.2f} | {med} | "
                     + " | ".join(f"{d[f'bits_{s}s'].mean():.2f}" for s in SECONDS) + " |")
    return lines


def who(log: GameLog) -> str:
    """Who played a game, for the strategy table: ``lab bot (<policy>)`` for the lab's bots
    (``meta["client"]["bot"]``), ``people`` otherwise."""
    bot = (log.meta.get("client") or {}).get("bot")
    return f"lab bot ({bot})" if bot else "people"


def strategy_lines(logs, out=None) -> list[str]:
    """The strategy classifier's mix of the games (``experiments.strategies.mix_rows``) per
    world, question and player kind (:func:`who`), under the coders' shares of Bramley et al.'s
    Exp 2, with the total variation distance to each goal's; also written as
    ``out/strategies.json`` where ``out`` is given."""
    from experiments.strategies import human_shares, mix_lines, mix_rows

    human = human_shares()
    rows = mix_rows(logs, key=lambda g: (who(g), g.world, g.task), human=human)
    if out is not None:
        import json
        atomic_write_text(os.path.join(out, "strategies.json"),
                          json.dumps(dict(human=human, groups=rows), indent=1) + "\n")
    return (["The classifier's labels (`physim.strategies`, primary labels, % of control "
             "periods) beside the coders' labels of Exp 2. No Exp 2 frames are public, so the "
             "two are compared as shares, not period by period. A game asked both questions "
             "(Exp 1) is set against both goals' mixes.", ""]
            + mix_lines(rows, human))


def read_games(args) -> list[GameLog]:
    if args.import_bramley:
        if not args.truth:
            raise SystemExit("--import-bramley needs --truth FILE.csv (the trials' truths)")
        return bramley.read_recordings(args.import_bramley, args.truth)
    if args.import_csv:
        return read_csv_logs(args.import_csv)
    if args.logs:
        return load_logs(args.logs)
    if not os.path.exists(args.db):
        raise SystemExit(f"no such database: {args.db}")
    from experiments.lab.games import read_games as read_lab_games
    return read_lab_games(args.db)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--import-bramley", metavar="FILE.json",
                     help="per-frame recordings in the format of Bramley et al. (2018)")
    src.add_argument("--import", dest="import_csv", metavar="FILE.csv",
                     help="a frame CSV in the schema of docs/humans.md")
    src.add_argument("--logs", metavar="GAMES.npz", help="physim game logs")
    src.add_argument("--db", metavar="DB", help="the lab's SQLite database")
    ap.add_argument("--truth", metavar="FILE.csv", help="truth table for --import-bramley")
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--agents", nargs="*", default=[], metavar="DIR",
                    help="agents' games to set beside the players (module docstring)")
    args = ap.parse_args(argv)
    try:
        logs = read_games(args)
    except (ValueError, FileNotFoundError) as e:
        raise SystemExit(str(e)) from None
    if not logs:
        raise SystemExit("no games to score")
    os.makedirs(args.out, exist_ok=True)
    trials, windows = score_games(logs)
    _write_table(trials, TRIAL_COLUMNS, os.path.join(args.out, "trials.csv"))
    _write_table(windows, WINDOW_COLUMNS, os.path.join(args.out, "windows.csv"))
    save_logs(os.path.join(args.out, "games.npz"), logs)
    lines = ["# Recorded games scored by the observer", "", f"{len(logs)} games.", ""]
    lines += report_lines(trials)
    lines += ["", "## Strategies", ""] + strategy_lines(logs, args.out)
    if args.agents:
        lines += ["", "## Players against agents", "",
                  "Frames count from the trial's start (the agents' 40-frame passive window "
                  "included); bits are the question's entropy drop.", ""]
        lines += people_against_agents(trials, agent_rows(args.agents))
    text = "\n".join(lines) + "\n"
    atomic_write_text(os.path.join(args.out, "report.md"), text)
    print(text)


if __name__ == "__main__":
    main()
