"""The numbers docs/humans.md quotes are the ones in the runs' files under docs/results/humans
(and in the shipped answer table)."""

import csv
import json
from pathlib import Path

import numpy as np

from physim import bramley

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "humans.md").read_text()
RESULTS = ROOT / "docs" / "results" / "humans"


def test_replay_fidelity_table_is_the_runs():
    result = json.loads((RESULTS / "replay_fidelity.json").read_text())["result"]
    rows = [("physim", g) for g in ("free", "touch", "collision", "held", "all_unheld")]
    rows += [("pybox2d", "free"), ("pybox2d", "collision")]
    for engine, group in rows:
        s = result[engine][group]
        cells = (f"| {s['count']} | {100 * s['within_1cm']:.1f}% | {1000 * s['median']:.1f} | "
                 f"{1000 * s['p99']:.1f} | {1000 * s['max']:.1f} |")
        assert f"| {engine} | {group.replace('_', ' ')} {cells}" in DOC, (engine, group)
    s = result["physim_jittered_start"]["collision"]
    assert (f"| collision | {s['count']} | {100 * s['within_1cm']:.1f}% | {1000 * s['median']:.1f} | "
            f"{1000 * s['p99']:.1f} | {1000 * s['max']:.1f} |") in DOC
    free = result["physim"]["free"]["count"] + result["physim"]["touch"]["count"]
    assert f"All {free} contact-free windows" in DOC


def test_recorded_trials_table_is_the_runs():
    with open(RESULTS / "exp1_trials.csv") as f:
        trials = list(csv.DictReader(f))
    for r in trials:
        cells = []
        for q in ("mass", "force"):
            cells.append(f"{r[q + '_truth']} | {r[q + '_map']} ({float(r[q + '_p_truth']):.2f}) | "
                         f"{r[q + '_answer']} ({float(r[q + '_confidence']):.0f}) | "
                         f"{float(r[q + '_bits_10s']):.2f} / {float(r[q + '_bits_30s']):.2f} / "
                         f"{float(r[q + '_bits_end']):.2f}")
        assert f"| {r['game']} | " + " | ".join(cells) + " |" in DOC, r["game"]
    frames = ", ".join(r["mass_frames_to_95"] for r in trials[:-1]) + " and " + trials[-1]["mass_frames_to_95"]
    assert f"(frames {frames})" in DOC.replace("\n", " ")


def test_people_accuracy_is_the_answer_tables():
    ans = [a for a in bramley.answers() if not a["practice"]]
    acc = {q: np.mean([a["correct"] for a in ans if a["question"] == q]) for q in ("mass", "force")}
    text = DOC.replace("\n", " ")
    assert f"On the {len(ans)} test trials" in text
    assert f"force question correctly in {acc['force']:.3f}" in text
    assert f"mass question in {acc['mass']:.3f}" in text


def test_people_and_agents_table_is_the_runs():
    from experiments.human_benchmark import markdown

    table = json.loads((RESULTS / "human_benchmark.json").read_text())["table"]
    for line in markdown(table).splitlines()[2:]:
        assert line in DOC, line
    text = DOC.replace("\n", " ")
    mass, force = table["mass"]["people"]["accuracy"], table["force"]["people"]["accuracy"]
    assert f"answered {mass:.2f} (mass) and {force:.2f} (force) correctly" in text
    worst = max(a["fisher_p_vs_people"] for q in table.values() for a in q["agents"].values())
    assert worst < 0.001 and "every p < 0.001" in text


def test_report_section_reads_the_benchmark_of_record(tmp_path):
    """reproduce --humans (and --full) reads docs/results/humans: the section's table is the
    committed benchmark's and its figure is drawn from the committed curves, in seconds."""
    from experiments.human_benchmark import markdown, reproduce_stage
    from experiments.report import humans_section

    result = reproduce_stage(tmp_path, RESULTS)
    assert (tmp_path / "humans" / "human_benchmark.png").stat().st_size > 10_000
    text = "\n".join(humans_section(result))
    table = json.loads((RESULTS / "human_benchmark.json").read_text())["table"]
    for line in markdown(table).splitlines():
        assert line in text, line


def test_scored_games_strategy_tables_are_the_runs():
    """The classifier's mixes of the recorded Exp 1 trials and of the lab's bots, as
    score_humans wrote them (strategies.json), are the tables of docs/humans.md."""
    from experiments.strategies import mix_lines

    for name in ("exp1_strategies.json", "lab_bots_strategies.json"):
        d = json.loads((RESULTS / name).read_text())
        for line in mix_lines(d["groups"], d["human"])[2:]:
            assert line in DOC, (name, line)

