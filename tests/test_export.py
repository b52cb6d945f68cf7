"""experiments.export: eval.jsonl / metrics.jsonl as tidy tables (docs/data.md). The games are
written by the functions that write evaluate's eval.jsonl (``game_records``, discrete and
mouse) from hand-made arrays; the metrics rows are written in the documented schema."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents import evaluation
from agents.mouse import evaluation as mouse_evaluation
from experiments import export, runs, stats

ROOT = Path(__file__).resolve().parents[1]
DONE = [2, 0, 3]  # actions per game: a game may end before its first action is recorded


def _discrete_games() -> list[dict]:
    n, t = len(DONE), 24
    rng = np.random.default_rng(0)
    near = rng.uniform(0.1, 2.0, (n, t)).astype(np.float32)
    near[0, 1] = np.nan  # an action that moves no puck
    games = dict(actions=rng.integers(0, 645, (n, t)).astype(np.int32),
                 target_bits=rng.uniform(0, 2, (n, t)).astype(np.float32),
                 mismatched_bits=rng.uniform(0, 1, (n, t)).astype(np.float32),
                 done_step=np.array(DONE, np.int32), solved=np.array([True, False, True]),
                 nearest_start=near, nearest_end=near + 0.5)
    return evaluation.game_records(games, np.array([4, 0, 19]))


def _mouse_games() -> list[dict]:
    n, t = 2, 96
    rng = np.random.default_rng(1)
    done = np.array([3, 96], np.int32)
    held = np.zeros((n, t), np.int32)
    held[0, 1:3] = 2
    games = dict(actions=rng.uniform(-1, 1, (n, t, 3)).astype(np.float32), held=held,
                 cursor=np.zeros((n, t, 2), np.float32),
                 target_bits=rng.uniform(0, 1, (n, t)).astype(np.float32),
                 mismatched_bits=rng.uniform(0, 1, (n, t)).astype(np.float32),
                 done_step=done, done_frame=10 * done, solved=np.array([True, False]))
    return mouse_evaluation.game_records(games, np.array([7, 8]))


EPISODES = [dict(episode=i, target_bits=1.5 + i, mismatched_bits=0.25 * i, steps=24 - i,
                 loss=None if i == 0 else 0.1 / i, epsilon=1.0 - 0.1 * i, condition=10 + i,
                 seed=3) for i in range(4)]
PROGRESS = [dict(kind="episode", step=32, wall_s=1.5, **{"episode/sum_reward": 0.5,
                                                          "episode/length": 12.0}),
            dict(kind="training", step=96, wall_s=3.25, **{"training/sps": 40.0,
                                                           "training/policy_loss": None,
                                                           "training/entropy_loss": -0.5})]


def _write(folder: Path, config=None, eval_rows=None, metrics=None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    if config is not None:
        (folder / "config.json").write_text(json.dumps(config))
    if eval_rows is not None:
        (folder / "eval.jsonl").write_text(runs.jsonl_text(eval_rows))
    if metrics is not None:
        (folder / "metrics.jsonl").write_text(runs.jsonl_text(metrics))
    return folder


def _export(*args) -> dict:
    return export.main([*map(str, args)])


def _csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _typed(table: str, rows: list[dict]) -> list[dict]:
    """CSV strings back to values by the table's column types ('' -> None)."""
    read = dict(string=str, int=int, float=float, bool=lambda s: {"true": True, "false": False}[s])
    return [{c: None if v == "" else read[export.COLUMNS[table][c]](v) for c, v in r.items()}
            for r in rows]


@pytest.fixture
def discrete_run(tmp_path) -> Path:
    return _write(tmp_path / "runs" / "mass_rqn" / "seed_3",
                  dict(task="mass", model="rqn", seed=3, preset="fast"),
                  _discrete_games(), EPISODES)


@pytest.fixture
def mouse_run(tmp_path) -> Path:
    return _write(tmp_path / "mouse", dict(kind="mouse_ppo", task="force", seed=5),
                  _mouse_games(), PROGRESS)


def test_discrete_run_one_row_per_game_action_and_episode(discrete_run, tmp_path, capsys):
    out = tmp_path / "out"
    assert _export(discrete_run, "--out", out) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["rows"] == dict(games=3, actions=sum(DONE), episodes=len(EPISODES))
    assert sorted(p.name for p in out.iterdir()) == ["actions.csv", "episodes.csv", "games.csv"]
    src = _discrete_games()
    run = str(discrete_run)

    games = _typed("games", _csv(out / "games.csv"))
    assert list(games[0]) == ["run", "task", "policy", "seed", "action_space", "game",
                              "condition", "done_step", "solved", "total_target_bits",
                              "total_mismatched_bits"]
    per_game = stats.per_game(src)
    for g, (row, r) in enumerate(zip(games, src)):
        assert (row["run"], row["task"], row["policy"], row["seed"]) == (run, "mass", "rqn", 3)
        assert row["action_space"] == "discrete" and row["game"] == g
        assert (row["condition"], row["done_step"], row["solved"]) == (
            r["condition"], r["done_step"], r["solved"])
        assert row["total_target_bits"] == per_game["target_bits"][g]
        assert row["total_mismatched_bits"] == per_game["mismatched_bits"][g]

    actions = _typed("actions", _csv(out / "actions.csv"))
    assert list(actions[0]) == ["run", "game", "k", "action", "object", "move", "target_bits",
                                "mismatched_bits", "cum_target_bits", "cum_mismatched_bits",
                                "nearest_start", "nearest_end"]
    assert [(a["game"], a["k"]) for a in actions] == [(0, 1), (0, 2), (2, 1), (2, 2), (2, 3)]
    cum = stats.cumulative(src)
    for a in actions:
        r, i = src[a["game"]], a["k"] - 1
        assert a["action"] == r["actions"][i]
        assert a["action"] == 5 * a["move"] + a["object"] and 0 <= a["object"] <= 4
        assert a["target_bits"] == r["target_bits"][i]
        assert a["mismatched_bits"] == r["mismatched_bits"][i]
        assert a["cum_target_bits"] == pytest.approx(cum[a["game"], i], abs=1e-12)
        assert a["nearest_start"] == r["nearest_start"][i]
        assert a["nearest_end"] == r["nearest_end"][i]
    assert actions[1]["nearest_start"] is None  # NaN in the game: null in eval.jsonl, empty here
    assert actions[-1]["cum_mismatched_bits"] == pytest.approx(sum(src[2]["mismatched_bits"]))

    episodes = _typed("episodes", _csv(out / "episodes.csv"))
    assert len(episodes) == len(EPISODES)
    for row, e in zip(episodes, EPISODES):
        assert row == dict(run=run, task="mass", policy="rqn", **e)


def test_mouse_run_per_window_and_metrics_long(mouse_run, tmp_path, capsys):
    out = tmp_path / "out"
    assert _export(mouse_run, "--out", out) == 0
    assert json.loads(capsys.readouterr().out)["rows"] == dict(games=2, actions=3 + 96,
                                                                progress=5)
    src = _mouse_games()
    games = _typed("games", _csv(out / "games.csv"))
    assert [(g["action_space"], g["task"], g["policy"], g["seed"]) for g in games] == [
        ("mouse", "force", "mouse_ppo", 5)] * 2
    assert [(g["condition"], g["done_step"], g["done_frame"], g["solved"], g["held_windows"])
            for g in games] == [(7, 3, 30, True, 2), (8, 96, 960, False, 0)]
    actions = _typed("actions", _csv(out / "actions.csv"))
    assert list(actions[0]) == ["run", "game", "k", "vx", "vy", "button", "held", "target_bits",
                                "mismatched_bits", "cum_target_bits", "cum_mismatched_bits"]
    for a in actions:
        r, i = src[a["game"]], a["k"] - 1
        assert [a["vx"], a["vy"], a["button"]] == r["actions"][i]
        assert a["held"] == r["held"][i] and a["target_bits"] == r["target_bits"][i]
    assert actions[95 + 3]["cum_target_bits"] == pytest.approx(sum(src[1]["target_bits"]))

    progress = _typed("progress", _csv(out / "progress.csv"))
    assert [(p["line"], p["kind"], p["step"], p["wall_s"], p["metric"], p["value"])
            for p in progress] == [
        (0, "episode", 32, 1.5, "episode/sum_reward", 0.5),
        (0, "episode", 32, 1.5, "episode/length", 12.0),
        (1, "training", 96, 3.25, "training/sps", 40.0),
        (1, "training", 96, 3.25, "training/policy_loss", None),
        (1, "training", 96, 3.25, "training/entropy_loss", -0.5)]
    assert {(p["task"], p["seed"]) for p in progress} == {("force", 5)}


def test_csv_and_parquet_agree(discrete_run, mouse_run, tmp_path, capsys):
    import pyarrow.parquet as pq
    assert _export(discrete_run, mouse_run, "--out", tmp_path / "c") == 0
    assert _export(discrete_run, mouse_run, "--format", "parquet", "--out", tmp_path / "p") == 0
    for name in ("games", "actions", "episodes", "progress"):
        from_csv = _typed(name, _csv(tmp_path / "c" / f"{name}.csv"))
        table = pq.read_table(tmp_path / "p" / f"{name}.parquet")
        assert table.column_names == list(from_csv[0])  # both action spaces' columns
        assert table.to_pylist() == from_csv, name
    assert str(pq.read_table(tmp_path / "p" / "games.parquet").schema.field("seed").type) == "int64"
    games = _typed("games", _csv(tmp_path / "c" / "games.csv"))
    assert [g["action_space"] for g in games] == ["discrete"] * 3 + ["mouse"] * 2
    assert games[0]["held_windows"] is None and games[3]["held_windows"] == 2
    assert not list((tmp_path / "p").glob("*.tmp"))


def test_files_folder_names_and_search(discrete_run, tmp_path, capsys):
    """A RUN may be an eval.jsonl file; without config.json the task, policy and seed come
    from reproduce's folder names; a search/ folder takes its parent's config."""
    base = _write(tmp_path / "baselines" / "force_random" / "seed_2", eval_rows=_discrete_games())
    other = _write(tmp_path / "misc", eval_rows=_discrete_games()[:1])
    (other / "eval.jsonl").rename(other / "games_of_a_friend.jsonl")
    search = _write(discrete_run / "search", eval_rows=_discrete_games()[:2])
    assert _export(base / "eval.jsonl", other / "games_of_a_friend.jsonl", search,
                   "--out", tmp_path / "out") == 0
    games = _typed("games", _csv(tmp_path / "out" / "games.csv"))
    assert [(g["run"], g["task"], g["policy"], g["seed"]) for g in games] == (
        [(str(base), "force", "random", 2)] * 3
        + [(str(other / "games_of_a_friend.jsonl"), None, None, None)]
        + [(str(search), "mass", "rqn+search", 3)] * 2)
    assert not (tmp_path / "out" / "episodes.csv").exists()  # no metrics.jsonl given
    assert _export(discrete_run / "metrics.jsonl", "--out", tmp_path / "log") == 0
    assert [p.name for p in (tmp_path / "log").iterdir()] == ["episodes.csv"]  # no eval.jsonl
    assert {e["run"] for e in _csv(tmp_path / "log" / "episodes.csv")} == {str(discrete_run)}


def _bad_inputs(tmp_path: Path, discrete_run: Path) -> dict:
    def file(name, text):
        (tmp_path / name).write_text(text)
        return [str(tmp_path / name)]
    short = dict(_discrete_games()[0], done_step=5)
    return {
        "missing": ([str(tmp_path / "nope")], "no such file or folder"),
        "empty folder": ([str(_write(tmp_path / "empty"))], "holds no eval.jsonl or metrics"),
        "not json": (file("x.jsonl", '{"condition": 1}\nnot json\n'), "line 2: not JSON"),
        "not an object": (file("y.jsonl", "[1, 2]\n"), "line 1: not a JSON object"),
        "metrics as games": (file("m.jsonl", runs.jsonl_text(EPISODES)),
                             "line 1: not an eval.jsonl game: no 'done_step' field"),
        "games as metrics": (
            [str(_write(tmp_path / "g", metrics=_discrete_games()) / "metrics.jsonl")],
            "line 1: not a metrics.jsonl row: no 'episode' field"),
        "list length": (file("z.jsonl", runs.jsonl_text([short])),
                        f"'actions' is {short['actions']}, not a list of done_step = 5 entries"),
        "action range": (file("a.jsonl", runs.jsonl_text([dict(short, done_step=2,
                                                                actions=[3, 645])])),
                         "actions[1] is 645, not an action 0..644"),
        "mouse row in a discrete file": (
            file("mix.jsonl", runs.jsonl_text(_discrete_games() + _mouse_games())),
            "line 4: not an eval.jsonl game: actions[0] is ["),
        "twice": ([str(discrete_run), str(discrete_run / "eval.jsonl")], "given twice"),
        "format": ([str(discrete_run), "--format", "xlsx"], "invalid choice: 'xlsx'"),
    }


def test_bad_input_exits_2_writes_nothing(discrete_run, tmp_path, capsys):
    for name, (args, message) in _bad_inputs(tmp_path, discrete_run).items():
        out = tmp_path / "out"
        with pytest.raises(SystemExit) as e:
            export.main(args + ["--out", str(out)])
        assert e.value.code == 2, name
        err = capsys.readouterr().err
        assert "error:" in err and message in err, (name, err)
        assert not out.exists(), name


def test_parquet_without_pyarrow_says_how_to_install(discrete_run, tmp_path, capsys,
                                                     monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # what an environment without it sees
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    with pytest.raises(SystemExit) as e:
        export.main([str(discrete_run), "--format", "parquet", "--out", str(tmp_path / "o")])
    assert e.value.code == 2
    assert "pip install pyarrow" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_as_a_command(discrete_run, tmp_path):
    """As a user runs it: a bad RUN exits 2 with an error line and no traceback; a good one
    replaces the earlier tables in place."""
    cmd = [sys.executable, "-m", "experiments.export", "--out", str(tmp_path / "out")]
    p = subprocess.run(cmd + [str(tmp_path / "nope")], cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 2 and "Traceback" not in p.stderr and p.stdout == ""
    assert p.stderr.strip().splitlines()[-1].endswith("no such file or folder")
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "games.csv").write_text("old\n")
    p = subprocess.run(cmd + [str(discrete_run)], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    assert len(_csv(tmp_path / "out" / "games.csv")) == 3
    assert sorted(q.name for q in (tmp_path / "out").iterdir()) == [
        "actions.csv", "episodes.csv", "games.csv"]
