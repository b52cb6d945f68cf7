"""Stored trials as data: ``physim.gamelog.GameLog`` objects and the researcher's exports.

``read_games(db)`` gives the committed trials of a study database as GameLogs, the one frame-log
type that the scorer, the strategy classifier and the human import share. Its fields follow
physim's convention: frame t's ``held`` and ``cursor`` are what the step t -> t + 1 applied
(the page records a row, then steps). ``meta`` holds the judgment and where the trial came from:

  answer               the judgment as the page sent it ({"choice": ...}, {"masses": [4]} or
                       {"forces": [6 words]})
  answers, confidence  {task: answer} in the scorer's terms (experiments.score_humans: the
                       answer word for "ab" questions, the 4 masses, or the 6 pair strengths
                       +3 attract / 0 / -3 repel in PAIRS order) and {task: the 0-100 rating}
  game                 "lab:<trial id>", the scorer's game id (its windows.csv "game" column)
  study, trial_index   the study's name, the trial's place in the participant's plan
  participant          the pseudonymous pid ("p-..."); never a recruiting site's ID
  browser, client      user agent, screen, and the trial's animation-frame timing
  complete             True for a committed trial (``include_incomplete`` adds the others)
  practice, passive_frames, trial_id, attempt, source, world_id, question, choices, seed

Exports (``python -m experiments.lab export --db DB --out DIR``; the same tables come from the
researcher routes): ``trials.csv``, one row per committed trial, and ``frames.csv``, one row per
frame (trial_id, frame, and ``store.FRAME_COLUMNS``). ``export_jsonl`` is one line per committed
trial with its frames, byte for byte the same for the same stored data.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from experiments.lab.store import FRAME_COLUMNS, Store
from physim.atomic_files import atomic_write_text
from physim.gamelog import GameLog

TRIAL_COLUMNS = ["trial_id", "participant", "study", "trial_index", "attempt", "task", "world",
                 "condition", "source", "practice", "status", "n_frames", "started",
                 "committed", "answer", "confidence", "true_masses", "true_forces",
                 "correct", "frame_ms_median", "frame_ms_p99"]


def _store(db) -> Store:
    if isinstance(db, Store):
        return db
    if not Path(db).exists():
        raise FileNotFoundError(f"no study database at {db}")
    return Store(db)


def _log(t: dict, frames: np.ndarray) -> GameLog:
    spec = json.loads(t["spec"])
    n = len(frames)
    client = json.loads(t["client"]) if t["client"] else {}
    answer = json.loads(t["answer"]) if t["answer"] else None
    scored = scorer_answer(spec, answer)
    meta = dict(answer=answer, game=f"lab:{t['id']}",
                answers={} if scored is None else {spec["task"]: scored},
                confidence={} if t["confidence"] is None else {spec["task"]: t["confidence"]},
                study=t["study"], trial_index=t["idx"],
                participant=t["pid"], browser=json.loads(t["browser"]), client=client,
                complete=t["status"] == "complete", status=t["status"],
                practice=spec["practice"], passive_frames=spec["passive_frames"],
                trial_id=t["id"], attempt=t["attempt"], source=spec.get("source"),
                world_id=spec.get("world_id"), question=spec["question"],
                choices=spec.get("choices"), seed=t["seed"])
    return GameLog(pos=frames[:, 5:13].reshape(n, 4, 2), vel=frames[:, 13:21].reshape(n, 4, 2),
                   cursor=frames[:, 1:3], held=frames[:, 4].astype(np.int8),
                   button=frames[:, 3] > 0, time_ms=frames[:, 0],
                   masses=np.asarray(spec["masses"]), forces=np.asarray(spec["forces"]),
                   task=spec["task"], world=spec["world"], condition=spec["condition"],
                   player=t["pid"], meta=meta)


STRENGTH = {"attract": 3.0, "none": 0.0, "repel": -3.0}


def scorer_answer(spec: dict, answer):
    """A judgment in the scorer's terms (module docstring), or None without one."""
    if not isinstance(answer, dict):
        return None
    if spec["question"] == "ab":
        return answer.get("choice")
    if spec["task"] == "mass":
        return [float(m) for m in answer["masses"]]
    return [STRENGTH[w] for w in answer["forces"]]


def read_games(db_path, include_incomplete: bool = False) -> list[GameLog]:
    """The committed trials of a study database, in trial-id order, as GameLogs (module
    docstring); with ``include_incomplete``, interrupted trials that hold frames too."""
    store = _store(db_path)
    out = []
    for t in store.trials(None if include_incomplete else "complete"):
        frames = store.frames(t["id"])
        if len(frames):
            out.append(_log(t, frames))
    return out


def correct(spec: dict, answer) -> object:
    """Whether a judgment names the truth: True / False, or for the "each" question the
    share of pucks (mass) or pairs (force) right; None where there is no answer."""
    if not isinstance(answer, dict):
        return None
    m = np.asarray(spec["masses"])
    f = np.asarray(spec["forces"])
    if spec["question"] == "ab":
        if spec["task"] == "mass":
            truth = "same" if m[0] == m[1] else ("A" if m[0] > m[1] else "B")
        else:
            truth = "none" if f[0, 1] == 0 else ("attract" if f[0, 1] > 0 else "repel")
        return answer.get("choice") == truth
    if spec["task"] == "mass":
        got = answer.get("masses")
        if not isinstance(got, list) or len(got) != 4:
            return None
        return float(np.mean(np.asarray(got, float) == m))
    got = answer.get("forces")
    if not isinstance(got, list) or len(got) != 6:
        return None
    iu = np.triu_indices(4, 1)
    truth = np.where(f[iu] > 0, "attract", np.where(f[iu] < 0, "repel", "none"))
    return float(np.mean(np.asarray(got) == truth))


def trial_rows(store: Store, status="complete") -> list[dict]:
    rows = []
    for t in store.trials(status):
        spec = json.loads(t["spec"])
        answer = json.loads(t["answer"]) if t["answer"] else None
        client = json.loads(t["client"]) if t["client"] else {}
        ft = client.get("frame_ms") or []
        rows.append(dict(
            trial_id=t["id"], participant=t["pid"], study=t["study"], trial_index=t["idx"],
            attempt=t["attempt"], task=spec["task"], world=spec["world"],
            condition=spec["condition"], source=spec.get("source", ""),
            practice=int(spec["practice"]), status=t["status"], n_frames=t["n_frames"],
            started=t["started"], committed=t["committed"] or "",
            answer=json.dumps(answer, sort_keys=True) if answer is not None else "",
            confidence="" if t["confidence"] is None else t["confidence"],
            true_masses=json.dumps(spec["masses"]), true_forces=json.dumps(spec["forces"]),
            correct="" if correct(spec, answer) is None else correct(spec, answer),
            frame_ms_median=f"{np.median(ft):.3f}" if ft else "",
            frame_ms_p99=f"{np.quantile(ft, 0.99):.3f}" if ft else ""))
    return rows


def trials_csv(store: Store, status="complete") -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, TRIAL_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(trial_rows(store, status))
    return buf.getvalue()


def frames_csv(store: Store, trial_ids=None) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["trial_id", "frame"] + FRAME_COLUMNS)
    ids = trial_ids if trial_ids is not None else [t["id"] for t in store.trials("complete")]
    for tid in ids:
        for i, r in enumerate(store.frames(tid)):
            w.writerow([tid, i] + [repr(float(x)) for x in r])
    return buf.getvalue()


def export_jsonl(store: Store) -> str:
    """One JSON line per committed trial: its trials.csv row and its frames (columnar)."""
    lines = []
    rows = {r["trial_id"]: r for r in trial_rows(store)}
    for tid, row in rows.items():
        fr = store.frames(tid)
        line = dict(row, frames={c: fr[:, i].tolist() for i, c in enumerate(FRAME_COLUMNS)})
        lines.append(json.dumps(line, sort_keys=True))
    return "".join(x + "\n" for x in lines)


def export(db_path, out_dir) -> list[Path]:
    """Write trials.csv and frames.csv of the committed trials into out_dir (atomically)."""
    store = _store(db_path)
    out = Path(out_dir)
    paths = [out / "trials.csv", out / "frames.csv"]
    atomic_write_text(paths[0], trials_csv(store))
    atomic_write_text(paths[1], frames_csv(store))
    return paths
