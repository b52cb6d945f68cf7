"""The command-line scripts as a newcomer meets them: an unwritable output path ends in exit code
2 and one ``error:`` line (no traceback, nothing half-written), and no upstream import noise
("Failed to import warp" from mujoco's mjx, which brax pulls in) reaches a command's output."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from experiments import demo, evaluate, protocol, render, reproduce, train

ROOT = Path(__file__).resolve().parents[1]
# /proc takes no new entries, even for root (who may write into a chmod 0o500 folder)
READ_ONLY = Path("/proc/physim-test-out")

CLIS = {
    "train": (train.main, []),
    "evaluate": (evaluate.main, ["--model", "random", "--task", "mass"]),
    "reproduce": (reproduce.main, ["--quick"]),
    "protocol": (protocol.main, []),
    "render": (render.main, ["--model", "random", "--task", "mass", "--condition", "0"]),
    "demo": (demo.main, []),
}


def _out(kind: str, tmp_path: Path, cli: str) -> Path:
    if kind == "read-only":
        d = READ_ONLY / "run"
    else:  # below a regular file
        (tmp_path / "a_file").write_text("x")
        d = tmp_path / "a_file" / "run"
    return d / "movie.gif" if cli == "render" else d


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs Linux's /proc")
@pytest.mark.parametrize("kind", ["read-only", "under-a-file"])
@pytest.mark.parametrize("cli", sorted(CLIS))
def test_unwritable_out_exits_2_with_one_error_line(cli, kind, tmp_path, capsys):
    main, args = CLIS[cli]
    out = _out(kind, tmp_path, cli)
    before = sorted(tmp_path.rglob("*"))
    with pytest.raises(SystemExit) as e:
        main(args + ["--out", str(out)])
    assert e.value.code == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0] and "cannot write there" in lines[0], cap.err
    assert cap.out == ""
    assert sorted(tmp_path.rglob("*")) == before  # nothing created, not even the probe


def test_unwritable_out_as_a_command(tmp_path):
    """The issue's case, run as a user would: exit code 2, one line, no traceback."""
    p = subprocess.run([sys.executable, "-m", "experiments.train", "--out", str(READ_ONLY)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert p.returncode == 2, p.stderr
    assert p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("python -m experiments.train: error: --out")
    assert "Traceback" not in p.stderr


def test_no_upstream_import_noise():
    code = "import physim.env, agents.dqn.training, experiments.train"
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    assert "Failed to import" not in p.stdout + p.stderr
    assert p.stdout == ""


def test_reproduce_ends_with_the_report_path_and_the_agents_table(capsys):
    from experiments import report

    report.print_summary(ROOT / "docs" / "results")
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"report: {ROOT / 'docs' / 'results' / 'report.md'}"
    assert lines[1].startswith("| policy | mass: actions to 95% | p vs random | force:")
    rows = {line.split(" | ")[0].strip("| "): line for line in lines[3:]}
    stats = json.loads((ROOT / "docs" / "results" / "stats.json").read_text())
    order = {"mlp": "MLP", "mlp_target": "MLP + target", "rqn": "RQN", "belief": "belief",
             "belief_search": "belief + search", "eig": "EIG planner"}
    present = [label for key, label in order.items() if key in stats["tasks"]["mass"]["vs_random"]]
    assert list(rows) == ["random"] + present
    assert present[-1] == "EIG planner" and "RQN" in present
    # each agent's cells are the pooled means and Welch p of stats.json, task by task
    for key, label in order.items():
        if label not in rows:
            continue
        cells = [f"{d['done_step']['a']['mean']:.2f} | {d['done_step']['welch']['p']:.2g}"
                 for d in (stats["tasks"][t]["vs_random"][key] for t in ("mass", "force"))]
        assert f"| {cells[0]} | {cells[1]} |" in rows[label]
