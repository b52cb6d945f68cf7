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
* ``DIR/report.md``: per world and question, the players' accuracy beside the observer's.
"""

from __future__ import annotations

import argparse
import math
import os

import jax.numpy as jnp
import numpy as np

from physim import bramley, recorded
from physim import observer as O
from physim.gamelog import GameLog, load_logs, save_logs
from physim.gamelog_csv import read_csv_logs
from physim.hypotheses import HypothesisSpace, reference_space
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
        """{question: log marginal [..., K]} of log posteriors [..., H]."""
        if self.name == bramley.NAME:
            lm, lf = bramley.question_marginals(log_posterior)
        else:
            lm, lf = O.marginals(jnp.asarray(log_posterior), self.space.n_masses,
                                 self.space.n_forces)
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
    if name == "paper":
        return World("paper", WorldConfig(), reference_space())
    if name == bramley.NAME:
        return World(name, bramley.WORLD, bramley.space())
    raise ValueError(f"unknown world preset {name!r}: expected paper or {bramley.NAME}")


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
    tmp = path_csv + ".tmp"
    df.to_csv(tmp, index=False)
    os.replace(tmp, path_csv)
    pq = path_csv[:-4] + ".parquet"
    df.to_parquet(pq + ".tmp", index=False)
    os.replace(pq + ".tmp", pq)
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
    text = "\n".join(["# Recorded games scored by the observer", "",
                      f"{len(logs)} games.", ""] + report_lines(trials)) + "\n"
    path = os.path.join(args.out, "report.md")
    with open(path + ".tmp", "w") as f:
        f.write(text)
    os.replace(path + ".tmp", path)
    print(text)


if __name__ == "__main__":
    main()
