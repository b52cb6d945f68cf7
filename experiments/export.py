"""Export runs' eval.jsonl and metrics.jsonl as long, tidy tables (CSV or Parquet).

    python -m experiments.export RUN [RUN ...] [--format {csv,parquet}] --out DIR

RUN is a run folder holding ``eval.jsonl``, ``metrics.jsonl`` or both, or one such file (a
file named ``metrics.jsonl`` is read as a training log, any other file as games). Writes into
DIR, each file atomically (the schema of every column: docs/data.md):

* ``games.<ext>``: one row per test game (every eval.jsonl line);
* ``actions.<ext>``: one row per action of a game (per 10-frame window for a mouse game);
* ``episodes.<ext>``: one row per training episode of a discrete run (its metrics.jsonl);
* ``progress.<ext>``: a mouse run's metrics.jsonl, one row per (line, metric).

Each table is written when some RUN gives its source (games and actions: an eval.jsonl);
nothing else in DIR is touched.

``run`` names a table's source: the RUN folder as given (for a file named eval.jsonl or
metrics.jsonl, its folder), so (run, game) keys a game across tables. ``task``, ``policy`` and
``seed`` come from the run's config.json (a ``search/`` folder: its parent's, policy
``<model>+search``), else from the folder names experiments.reproduce uses
(``<task>_<policy>/seed_<s>``), else are empty. Bad input (a missing RUN, a line that is not
JSON or not a row of the expected kind, a RUN given twice, parquet without pyarrow) exits
with code 2 and an error line naming it, before anything is written. Prints one JSON line:
the tables written and their row counts.
"""

from __future__ import annotations

import argparse
import csv
import importlib
import json
import math
import re
import sys
from pathlib import Path

from experiments import runs
from physim.actions import N_ACTIONS, N_OBJECTS
from physim.observer import TARGETS

FORMATS = ("csv", "parquet")
S, I, F, B = "string", "int", "float", "bool"
COLUMNS = {  # every table's columns in order, with their types
    "games": dict(run=S, task=S, policy=S, seed=I, action_space=S, game=I, condition=I,
                  done_step=I, done_frame=I, solved=B, total_target_bits=F,
                  total_mismatched_bits=F, held_windows=I),
    "actions": dict(run=S, game=I, k=I, action=I, object=I, move=I, vx=F, vy=F, button=F,
                    held=I, target_bits=F, mismatched_bits=F, cum_target_bits=F,
                    cum_mismatched_bits=F, nearest_start=F, nearest_end=F),
    "episodes": dict(run=S, task=S, policy=S, seed=I, episode=I, condition=I, steps=I,
                     target_bits=F, mismatched_bits=F, loss=F, epsilon=F),
    "progress": dict(run=S, task=S, policy=S, seed=I, line=I, kind=S, step=I, wall_s=F,
                     metric=S, value=F),
}
ONLY = {  # columns of one action space only: in a table when one of its rows has them
    "games": {"done_frame", "held_windows"},
    "actions": {"action", "object", "move", "nearest_start", "nearest_end", "vx", "vy",
                "button", "held"},
}


class BadInput(ValueError):
    """An input that is not what the export reads (the message names it)."""


def _int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


INT = (_int, "an integer")
NUM = (_num, "a number")
NUM_OR_NULL = (lambda x: x is None or _num(x), "a number or null")


def read_rows(path: Path) -> list[tuple[int, dict]]:
    """(line number, JSON object) of each line of a JSONL file (blank lines skipped);
    BadInput names the first line that is not one."""
    try:
        lines = Path(path).read_text().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise BadInput(f"{path}: cannot read it as text ({e})") from None
    rows = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except ValueError:
            raise BadInput(f"{path} line {n}: not JSON (is it a JSONL file?)") from None
        if not isinstance(row, dict):
            raise BadInput(f"{path} line {n}: not a JSON object")
        rows.append((n, row))
    return rows


def _show(x) -> str:
    text = repr(x)
    return text if len(text) <= 40 else text[:36] + " ..."


def _need(row: dict, where: str, checks: dict) -> None:
    for key, (ok, what) in checks.items():
        if key not in row:
            raise BadInput(f"{where}: no {key!r} field")
        if not ok(row[key]):
            raise BadInput(f"{where}: {key!r} is {_show(row[key])}, not {what}")


def check_game(row: dict, where: str, mouse: bool) -> None:
    """BadInput unless ``row`` is an eval.jsonl game (a mouse game's when ``mouse``)."""
    _need(row, where, dict(condition=INT, done_step=(lambda v: _int(v) and v >= 0,
                                                     "a count (an integer >= 0)"),
                           solved=(lambda v: isinstance(v, bool), "true or false")))
    if mouse:
        _need(row, where, dict(done_frame=INT))
        per_step = dict(actions=(lambda a: isinstance(a, list) and len(a) == 3
                                 and all(_num(x) for x in a), "[vx, vy, button]"),
                        held=(lambda h: _int(h) and 0 <= h < N_OBJECTS,
                              f"a puck 0..{N_OBJECTS - 1}"))
    else:
        per_step = dict(actions=(lambda a: _int(a) and 0 <= a < N_ACTIONS,
                                 f"an action 0..{N_ACTIONS - 1}"))
        per_step.update({name: NUM_OR_NULL for name in ("nearest_start", "nearest_end")
                         if name in row})
    per_step.update(target_bits=NUM, mismatched_bits=NUM)
    k = row["done_step"]
    _need(row, where, {name: (lambda v: isinstance(v, list) and len(v) == k,
                              f"a list of done_step = {k} entries") for name in per_step})
    for name, (ok, what) in per_step.items():
        for i, x in enumerate(row[name]):
            if not ok(x):
                raise BadInput(f"{where}: {name}[{i}] is {_show(x)}, not {what}")


def check_metrics(row: dict, where: str, mouse: bool) -> None:
    """BadInput unless ``row`` is a metrics.jsonl line (a mouse run's when ``mouse``)."""
    if mouse:
        _need(row, where, dict(kind=(lambda v: v in ("episode", "training"),
                                     "'episode' or 'training'"), step=INT, wall_s=NUM))
        _need(row, where, {key: NUM_OR_NULL for key in row
                           if key not in ("kind", "step", "wall_s")})
    else:
        _need(row, where, dict(episode=INT, condition=INT, steps=INT, seed=INT,
                               target_bits=NUM, mismatched_bits=NUM, loss=NUM_OR_NULL,
                               epsilon=NUM_OR_NULL))


def _is_mouse(rows: list[dict], field: str) -> bool:
    return bool(rows) and field in rows[0]


def run_info(folder: Path) -> dict:
    """task, policy and seed of the run in ``folder`` (None where not known)."""
    info = dict(task=None, policy=None, seed=None)
    suffix = ""
    cfg_file = folder / "config.json"
    if not cfg_file.is_file() and folder.name == "search":
        cfg_file, suffix = folder.parent / "config.json", "+search"
    try:
        cfg = json.loads(cfg_file.read_text())
    except (OSError, ValueError):
        cfg = None
    if isinstance(cfg, dict):
        text = lambda v: v if isinstance(v, str) and v else None  # noqa: E731
        policy = text(cfg.get("model")) or text(cfg.get("kind"))
        info.update(task=text(cfg.get("task")), policy=policy and f"{policy}{suffix}",
                    seed=cfg.get("seed") if _int(cfg.get("seed")) else None)
        return info
    name = folder.name
    m = re.fullmatch(r"seed_(\d+)", name)
    if m:
        info["seed"], name = int(m.group(1)), folder.parent.name
    task, _, policy = name.partition("_")
    if task in TARGETS and policy:
        info.update(task=task, policy=policy)
    return info


def sources(paths: list[Path]) -> list[tuple[str, str, Path]]:
    """(run label, "eval" or "metrics", file) of each RUN; BadInput if a RUN is missing,
    holds neither file, or names a file another RUN already gave."""
    out, seen = [], set()
    for p in paths:
        if p.is_dir():
            found = [(str(p), kind, p / f"{kind}.jsonl") for kind in ("eval", "metrics")
                     if (p / f"{kind}.jsonl").is_file()]
            if not found:
                raise BadInput(f"{p}: holds no eval.jsonl or metrics.jsonl")
        elif p.is_file():
            kind = "metrics" if p.name == "metrics.jsonl" else "eval"
            label = str(p.parent) if p.name in ("eval.jsonl", "metrics.jsonl") else str(p)
            found = [(label, kind, p)]
        else:
            raise BadInput(f"{p}: no such file or folder")
        for label, kind, f in found:
            if (label, kind) in seen:
                raise BadInput(f"{f}: given twice")
            seen.add((label, kind))
        out += found
    return out


def _cumsum(xs):
    total, out = 0.0, []
    for x in xs:
        total += x
        out.append(total)
    return out


def game_tables(run: str, info: dict, rows: list[dict]) -> tuple[list[dict], list[dict]]:
    """(games rows, actions rows) of one eval.jsonl's checked rows."""
    mouse = _is_mouse(rows, "done_frame")
    games, actions = [], []
    for g, r in enumerate(rows):
        game = dict(run=run, **info, action_space="mouse" if mouse else "discrete", game=g,
                    condition=r["condition"], done_step=r["done_step"], solved=r["solved"],
                    total_target_bits=sum(r["target_bits"]),
                    total_mismatched_bits=sum(r["mismatched_bits"]))
        if mouse:
            game.update(done_frame=r["done_frame"], held_windows=sum(h > 0 for h in r["held"]))
        games.append(game)
        cum_t, cum_m = _cumsum(r["target_bits"]), _cumsum(r["mismatched_bits"])
        for i, a in enumerate(r["actions"]):
            row = dict(run=run, game=g, k=i + 1)
            if mouse:
                row.update(vx=a[0], vy=a[1], button=a[2], held=r["held"][i])
            else:
                row.update(action=a, object=a % N_OBJECTS, move=a // N_OBJECTS)
            row.update(target_bits=r["target_bits"][i], mismatched_bits=r["mismatched_bits"][i],
                       cum_target_bits=cum_t[i], cum_mismatched_bits=cum_m[i])
            if not mouse:
                row.update({name: r[name][i] for name in ("nearest_start", "nearest_end")
                            if name in r})
            actions.append(row)
    return games, actions


EPISODE_FIELDS = ("episode", "condition", "steps", "target_bits", "mismatched_bits", "loss",
                  "epsilon")


def metrics_table(run: str, info: dict, rows: list[dict]) -> tuple[str, list[dict]]:
    """("episodes" or "progress", its rows) of one metrics.jsonl's checked rows."""
    if not _is_mouse(rows, "kind"):  # the seed a row names is its own
        return "episodes", [dict(run=run, **{**info, "seed": r["seed"]},
                                 **{c: r[c] for c in EPISODE_FIELDS}) for r in rows]
    out = []
    for n, r in enumerate(rows):
        for key, value in r.items():
            if key not in ("kind", "step", "wall_s"):
                out.append(dict(run=run, **info, line=n, kind=r["kind"], step=r["step"],
                                wall_s=r["wall_s"], metric=key, value=value))
    return "progress", out


def build(paths: list[Path]) -> dict[str, list[dict]]:
    """Every table's rows: games and actions when an eval.jsonl was given, episodes /
    progress when a metrics.jsonl of that kind was; BadInput on the first bad input."""
    tables = {}
    for run, kind, path in sources(paths):
        numbered = read_rows(path)
        rows = [r for _, r in numbered]
        info = run_info(Path(run) if Path(run).is_dir() else path.parent)
        if kind == "eval":
            mouse = _is_mouse(rows, "done_frame")
            for n, row in numbered:
                check_game(row, f"{path} line {n}: not an eval.jsonl "
                                f"{'mouse ' if mouse else ''}game", mouse)
            games, actions = game_tables(run, info, rows)
            tables.setdefault("games", []).extend(games)
            tables.setdefault("actions", []).extend(actions)
        else:
            mouse = _is_mouse(rows, "kind")
            for n, row in numbered:
                check_metrics(row, f"{path} line {n}: not a metrics.jsonl "
                                   f"{'mouse ' if mouse else ''}row", mouse)
            name, rows = metrics_table(run, info, rows)
            tables.setdefault(name, []).extend(rows)
    return tables


def columns(table: str, rows: list[dict]) -> list[str]:
    """The table's columns: all but the other action space's (absent from every row)."""
    only = ONLY.get(table, set())
    return [c for c in COLUMNS[table] if c not in only or any(c in r for r in rows)]


def _cell(x) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return ""
    if isinstance(x, bool):
        return "true" if x else "false"
    return repr(x) if isinstance(x, float) else str(x)


def write_csv(path: Path, table: str, rows: list[dict]) -> None:
    cols = columns(table, rows)

    def write(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(cols)
            w.writerows([_cell(r.get(c)) for c in cols] for r in rows)
    runs.atomic_write(path, write)


def write_parquet(path: Path, table: str, rows: list[dict]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    types = dict(string=pa.string(), int=pa.int64(), float=pa.float64(), bool=pa.bool_())
    cols = columns(table, rows)
    nan = lambda x: None if isinstance(x, float) and math.isnan(x) else x  # noqa: E731
    data = pa.table({c: pa.array([nan(r.get(c)) for r in rows], types[COLUMNS[table][c]])
                     for c in cols})
    runs.atomic_write(path, lambda tmp: pq.write_table(data, tmp))


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m experiments.export",
                                 description="Export eval.jsonl / metrics.jsonl as tidy "
                                             "tables: one row per game, per action, per "
                                             "training episode.")
    ap.add_argument("runs", type=Path, nargs="+", metavar="RUN",
                    help="a run folder (eval.jsonl and/or metrics.jsonl) or an eval.jsonl file")
    ap.add_argument("--format", choices=FORMATS, default="csv", help="default: csv")
    ap.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for the tables")
    args = ap.parse_args(argv)
    runs.check_writable(ap, args.out)
    if args.format == "parquet":
        try:
            importlib.import_module("pyarrow.parquet")
        except ImportError:
            ap.error("--format parquet needs pyarrow: pip install pyarrow")
    try:
        tables = build(args.runs)
    except BadInput as e:
        ap.error(str(e))
    write = write_csv if args.format == "csv" else write_parquet
    for name, rows in tables.items():
        write(args.out / f"{name}.{args.format}", name, rows)
    print(json.dumps(dict(out=str(args.out), format=args.format,
                          rows={name: len(rows) for name, rows in tables.items()})))
    return 0


if __name__ == "__main__":
    sys.exit(main())
