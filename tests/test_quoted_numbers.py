"""Every number the README and the docs quote from the reproduction of record is the one in
its files: ``docs/results/stats.json`` (and ``report.md`` beside it, for the wall time).

The README's table "Which agent to use" is checked cell by cell; the other quotes are listed
in QUOTES as (file, stats.json key path, format), and each formatted value must appear in its
file. Change a quoted number by hand, or rerun the reproduction without updating the docs,
and a test here fails.
"""

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
STATS = json.loads((RESULTS / "stats.json").read_text())


def lookup(path: str):
    """stats.json value at a key path "a/b/c"."""
    value = STATS
    for key in path.split("/"):
        value = value[key]
    return value


def f2(x) -> str:
    return f"{x:.2f}"


def p_value(p) -> str:
    """As the docs write p: two significant digits, in exponent form below 0.001."""
    return f"{p:.1e}" if p < 1e-3 else f"{p:#.2g}"


def ms(x) -> str:
    return f"{x * 1e3:.1f} ms"


def seconds(x) -> str:
    return f"{x:.2f} s"


def times(x) -> str:
    return f"{x:.0f}x"


def ratio(x) -> str:
    return f"{x:.2f}x"


SIDE = "tasks/{task}/side_by_side/{policy}/"

# README "Which agent to use": row label -> policy key of stats.json
README_ROWS = {"random": "random", "MLP": "mlp", "MLP + target": "mlp_target", "RQN": "rqn",
               "belief": "belief", "belief + search": "belief_search", "EIG planner": "eig"}


def readme_row(policy: str) -> list[str]:
    """The cells the README's table must hold for a policy, from stats.json: per task the
    mean actions, p against random and p against the planner, then bits after 3 actions."""
    cells = []
    for task in ("mass", "force"):
        side = lookup(f"tasks/{task}/side_by_side")[policy]
        cells.append(f2(side["done_step"]["mean"]))
        cells.append(p_value(side["vs_random"]["p"]) if policy != "random" else "")
        vs_eig = side.get("vs_eig") if policy in ("belief", "belief_search") else None
        cells.append(p_value(vs_eig["p"]) if vs_eig else "")
    if policy == "random":  # the random row's p is the planner's test against it
        for i, task in ((2, "mass"), (5, "force")):
            cells[i] = p_value(lookup(SIDE.format(task=task, policy="eig") + "vs_random/p"))
    bits = [f2(lookup(SIDE.format(task=t, policy=policy) + "bits_after/3"))
            for t in ("mass", "force")]
    return cells + [", ".join(bits)]


def table_rows(text: str, heading: str) -> dict[str, list[str]]:
    """{row label: its cells} of the first Markdown table after ``heading`` (bold marks
    dropped)."""
    section = text.split(heading, 1)[1]
    rows = {}
    for line in section.splitlines():
        if not line.startswith("|"):
            if rows:
                break
            continue
        cells = [c.strip().replace("**", "") for c in line.strip().strip("|").split("|")]
        if cells[0] in ("policy", "") or set(cells[0]) <= set("-:"):
            continue
        rows[cells[0]] = cells[1:]
    return rows


def test_the_readme_table_is_the_reproductions():
    rows = table_rows((ROOT / "README.md").read_text(), "## Which agent to use")
    assert set(rows) == set(README_ROWS), sorted(rows)
    for label, policy in README_ROWS.items():
        assert rows[label] == readme_row(policy), label


def frames(x) -> str:
    """Actions to 95% as frames (40 a discrete action)."""
    return f"{round(40 * x)}"


def one_in(x) -> str:
    return f"1/{x:.0f}"


def p_rough(p) -> str:
    return f"{p:.0e}".replace("e-0", "e-")


def _decision(task, key):
    return f"decision_cost/{task}/{key}"


QUOTES = [
    ("README.md", SIDE.format(task="mass", policy="belief") + "ratio_to_eig", ratio),
    ("README.md", SIDE.format(task="force", policy="belief") + "ratio_to_eig", ratio),
    ("README.md", SIDE.format(task="mass", policy="belief_search") + "ratio_to_eig", ratio),
    ("README.md", SIDE.format(task="force", policy="belief_search") + "ratio_to_eig", ratio),
    ("README.md", _decision("mass", "ratio"), times),
    ("README.md", _decision("force", "ratio"), times),
    ("README.md", _decision("mass", "search_ratio"), times),
    ("README.md", _decision("force", "search_ratio"), times),
    ("README.md", SIDE.format(task="mass", policy="mlp") + "vs_random/p", p_value),
]
for _task in ("mass", "force"):
    for _policy in ("random", "mlp", "mlp_target", "rqn", "belief", "belief_search", "eig"):
        QUOTES.append(("docs/agents.md", SIDE.format(task=_task, policy=_policy)
                       + "done_step/mean", f2))
    for _policy in ("mlp", "mlp_target", "rqn", "belief", "belief_search", "eig"):
        QUOTES.append(("docs/agents.md", SIDE.format(task=_task, policy=_policy)
                       + "vs_random/p", p_value))
    for _policy in ("belief", "belief_search"):
        for _key in ("done_step/sd", "ratio_to_eig", "bits_after/3"):
            QUOTES.append(("docs/agents.md", SIDE.format(task=_task, policy=_policy) + _key, f2))
    for _k in ("1", "2", "3"):
        for _policy in ("belief", "eig"):
            QUOTES.append(("docs/agents.md", SIDE.format(task=_task, policy=_policy)
                           + f"bits_after/{_k}", f2))
    QUOTES += [("docs/agents.md", _decision(_task, "policy_s"), ms),
               ("docs/agents.md", _decision(_task, "planner_s"), seconds),
               ("docs/agents.md", _decision(_task, "ratio"), times),
               ("docs/agents.md", _decision(_task, "search_s"), ms),
               ("docs/agents.md", _decision(_task, "search_ratio"), times)]


for _task in ("mass", "force"):
    for _policy in ("random", "belief", "eig"):
        QUOTES.append(("docs/mouse.md", SIDE.format(task=_task, policy=_policy)
                       + "done_step/mean", frames))
    for _policy in ("random", "rqn", "belief", "eig"):
        QUOTES.append(("docs/results/README.md", SIDE.format(task=_task, policy=_policy)
                       + "done_step/mean", f2))
    QUOTES.append(("docs/results/README.md", SIDE.format(task=_task, policy="rqn")
                   + "vs_random/p", p_value))
    for _policy in ("belief", "belief_search"):
        QUOTES.append(("docs/results/README.md", SIDE.format(task=_task, policy=_policy)
                       + "ratio_to_eig", ratio))
QUOTES += [("docs/results/README.md", _decision("mass", "policy_s"), ms),
           ("docs/results/README.md", _decision("mass", "planner_s"), seconds),
           ("docs/results/README.md", _decision("mass", "ratio"), one_in),
           ("docs/results/README.md", _decision("mass", "search_s"), ms),
           ("docs/results/README.md", _decision("mass", "search_ratio"), one_in),
           ("docs/results/README.md", "distance_both_tasks/start/mean", f2),
           ("docs/results/README.md", "distance_both_tasks/end/mean", f2),
           ("docs/results/README.md", "distance_both_tasks/welch/p", p_rough)]


@pytest.mark.parametrize("doc, path, fmt", QUOTES,
                         ids=[f"{d}:{p}" for d, p, _ in QUOTES])
def test_a_quoted_number_is_the_reproductions(doc, path, fmt):
    text = (ROOT / doc).read_text()
    want = fmt(lookup(path))
    assert re.search(r"(?<![\d.])" + re.escape(want) + r"(?![\d])", text), (
        f"{doc} does not quote {path} = {want}")


def test_the_wall_time_quoted_is_the_reports():
    """The README and docs/results/README.md give the report's own wall time."""
    seconds_ = re.search(r"Wall time of this call: (\d+) s", (RESULTS / "report.md").read_text())
    assert seconds_, "report.md states no wall time"
    s = int(seconds_.group(1))
    want = f"{s:,} s"
    for doc in ("README.md", "docs/results/README.md"):
        assert want in (ROOT / doc).read_text(), f"{doc} does not quote the wall time {want}"
