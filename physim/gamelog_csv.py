"""GameLogs as one CSV of frames: the column schema other labs' recordings are imported in.

One row per frame, games one after another (docs/humans.md, "Importing recordings"):

* ``game``: an id, the same on every row of a game (rows of a game must be contiguous and
  in frame order);
* ``frame`` (0, 1, ...), ``time_ms``;
* ``cursor_x``, ``cursor_y`` (m; empty where unknown), ``held`` (0 none, 1..4 the puck held
  during the step to the next frame), ``button`` (0/1);
* ``x1``, ``y1``, ``vx1``, ``vy1``, ..., ``vy4``: the four pucks (m, m/s);
* per game, read from the game's first row: ``world`` (paper or bramley2018), ``task``
  (mass, force or both), ``player``, ``m1``..``m4`` (true masses), ``lf1``..``lf6`` (true pair
  forces in ``physim.bramley.LF_PAIRS`` order: (1,2), (1,3), (1,4), (2,3), (2,4), (3,4)),
  and optionally ``answer_mass``, ``answer_force``, ``confidence_mass``, ``confidence_force``.
"""

from __future__ import annotations

import csv
import os

import numpy as np

from physim.atomic_files import atomic_write
from physim.bramley import LF_PAIRS, force_matrix
from physim.gamelog import GameLog

PUCK_COLUMNS = tuple(f"{c}{k}" for k in range(1, 5) for c in ("x", "y", "vx", "vy"))
FRAME_COLUMNS = ("game", "frame", "time_ms", "cursor_x", "cursor_y", "held", "button") + PUCK_COLUMNS
GAME_COLUMNS = (("world", "task", "player") + tuple(f"m{k}" for k in range(1, 5))
                + tuple(f"lf{k}" for k in range(1, 7)))
ANSWER_COLUMNS = ("answer_mass", "answer_force", "confidence_mass", "confidence_force")


def _float(x):
    return float("nan") if x in ("", None) else float(x)


def read_csv_logs(path) -> list[GameLog]:
    """The games of a frame CSV in the schema above; ValueError naming the first problem."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"no such file: {path}")
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in FRAME_COLUMNS + GAME_COLUMNS if c not in (reader.fieldnames or ())]
        if missing:
            raise ValueError(f"{path}: missing columns {missing}")
        games: dict[str, list[dict]] = {}
        order = []
        last = None
        for n, row in enumerate(reader, start=2):
            g = row["game"]
            if g != last and g in games:
                raise ValueError(f"{path}, line {n}: the rows of game {g!r} are not contiguous")
            if g not in games:
                games[g] = []
                order.append(g)
            games[g].append(row)
            last = g
    logs = []
    for g in order:
        rows = games[g]
        frames = [int(r["frame"]) for r in rows]
        if frames != list(range(frames[0], frames[0] + len(frames))):
            raise ValueError(f"{path}: game {g!r}: frames must be consecutive and in order")
        num = lambda cols: np.array([[_float(r[c]) for c in cols] for r in rows])  # noqa: E731
        pucks = num(PUCK_COLUMNS).reshape(-1, 4, 4)
        first = rows[0]
        meta = {"game": g}
        for q in ("mass", "force"):
            a = first.get(f"answer_{q}")
            if a:
                meta.setdefault("answers", {})[q] = a
                meta.setdefault("confidence", {})[q] = _float(first.get(f"confidence_{q}"))
        try:
            logs.append(GameLog(
                pos=pucks[..., :2], vel=pucks[..., 2:], cursor=num(("cursor_x", "cursor_y")),
                held=num(("held",))[:, 0].astype(np.int64), button=num(("button",))[:, 0] > 0,
                time_ms=num(("time_ms",))[:, 0], masses=[_float(first[f"m{k}"]) for k in range(1, 5)],
                forces=force_matrix([_float(first[f"lf{k}"]) for k in range(1, 7)]),
                task=first["task"], world=first["world"], player=first["player"], meta=meta))
        except ValueError as e:
            raise ValueError(f"{path}: game {g!r}: {e}") from None
    if not logs:
        raise ValueError(f"{path}: no frames")
    return logs


def _csv_rows(logs, ids):
    """The schema's rows of GameLogs ``logs`` named ``ids``, one per frame."""
    for gid, g in zip(ids, logs):
        answers = g.meta.get("answers", {})
        conf = g.meta.get("confidence", {})
        per_game = ([g.world, g.task, g.player] + [repr(float(m)) for m in g.masses]
                    + [repr(float(g.forces[i, j])) for i, j in LF_PAIRS]
                    + [answers.get("mass", ""), answers.get("force", ""),
                       conf.get("mass", ""), conf.get("force", "")])
        for t in range(g.n_frames):
            cur = ["" if not np.isfinite(c) else repr(float(c)) for c in g.cursor[t]]
            pucks = [repr(float(v)) for k in range(4)
                     for v in (g.pos[t, k, 0], g.pos[t, k, 1], g.vel[t, k, 0], g.vel[t, k, 1])]
            yield ([gid, t, repr(float(g.time_ms[t]))] + cur
                   + [int(g.held[t]), int(g.button[t])] + pucks + per_game)


def write_csv_logs(path, logs, game_ids=None) -> None:
    """Write GameLogs in the schema above (atomically)."""
    logs = list(logs)
    ids = list(game_ids) if game_ids is not None else [str(i) for i in range(len(logs))]

    def write(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(FRAME_COLUMNS + GAME_COLUMNS + ANSWER_COLUMNS)
            w.writerows(_csv_rows(logs, ids))
    atomic_write(path, write)
