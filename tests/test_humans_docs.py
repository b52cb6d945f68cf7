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
    ps = sorted((a["fisher_p_vs_people"], q, name) for q, e in table.items()
                for name, a in e["agents"].items())
    assert ps[-1][1:] == ("force", "scripted") and ps[-2][0] < 0.001
    assert (f"Fisher p = {ps[-1][0]:.2g} at most, for the scripted mouse controller on force; "
            "below 0.001 for every other agent") in text
    assert all(a["accuracy"] == 1.0 for a in table["mass"]["agents"].values())
    force = [a["accuracy"] for a in table["force"]["agents"].values()]
    assert f"force question in {min(force):.2f}-{max(force):.2f} of trials" in text
    t99 = [next(t for t, x in zip(a["curves"]["time_s"], a["curves"]["accuracy"]) if x >= 0.99)
           for a in table["mass"]["agents"].values()]
    assert f"in 99% of them by {min(t99):.0f}-{max(t99):.0f} s" in text
    mass_agents, force_agents = table["mass"]["agents"], table["force"]["agents"]
    belief, plan, rand = (force_agents[k] for k in ("belief", "planner", "random"))
    for k in ("bits_5s", "bits_10s"):
        best = max(a[k] for a in mass_agents.values())
        assert all(best - mass_agents[n][k] < 1e-3 for n in ("belief", "mouse_ppo")), k
        assert all(plan[k] >= a[k] for a in force_agents.values())
    assert all(belief["bits_30s"] >= a["bits_30s"] for a in force_agents.values())
    text1 = " ".join(DOC.split())
    assert (f"seeds) and mouse PPO gather the whole {mass_agents['belief']['bits_5s']:.2f} bits of "
            f"the mass question by 5 s (the planner {mass_agents['planner']['bits_5s']:.2f} "
            f"too)") in text1
    ppo, rnd, scr = (force_agents[k] for k in ("mouse_ppo", "mouse_random", "scripted"))
    assert ppo["bits_30s"] < rnd["bits_30s"] and ppo["bits_10s"] > rnd["bits_10s"] - 0.05
    assert (f"Mouse PPO is right in {ppo['accuracy']:.2f} of the force trials but gathers fewer "
            f"bits there by 30 s than random mouse actions, {ppo['bits_30s']:.2f} against "
            f"{rnd['bits_30s']:.2f} (by 10 s {ppo['bits_10s']:.2f} against {rnd['bits_10s']:.2f}; "
            f"the scripted controller {scr['bits_30s']:.2f} by 30 s)") in text1
    assert [a["seeds"] for a in (ppo, mass_agents["mouse_ppo"])] == [3, 3]
    assert (f"the planner gathers the most by 5 and 10 s ({plan['bits_5s']:.2f} and "
            f"{plan['bits_10s']:.2f} bits, against the belief agent's {belief['bits_5s']:.2f} and "
            f"{belief['bits_10s']:.2f} and random actions' {rand['bits_5s']:.2f} and "
            f"{rand['bits_10s']:.2f}), and the belief agent the most by 30 s "
            f"({belief['bits_30s']:.2f} bits; the planner {plan['bits_30s']:.2f}, random actions "
            f"{rand['bits_30s']:.2f})") in text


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



def test_benchmark_strategy_tables_are_the_runs():
    """The classifier's mixes of the human benchmark's games (experiments.strategies over its
    frame logs, benchmark_strategies.json): the tables and the closest policy per goal that
    docs/humans.md quotes."""
    from experiments.strategies import goal_table, people_table

    d = json.loads((RESULTS / "benchmark_strategies.json").read_text())
    for line in people_table(d)[2:] + goal_table(d)[2:]:
        assert line in DOC, line
    text = DOC.replace("\n", " ")
    for goal in ("mass", "force"):
        c = d["claims"]["closest_to_people"][goal]
        assert f"{goal} goal: **{c['policy']}** (TV {c['tv']:.2f})" in text, goal
    c = d["claims"]
    # the goal-blind players play the same games on both questions
    blind = ("random", "mouse_random", "scripted")
    assert all(c[k][pl]["p"] == 1.0 for pl in blind
               for k in ("mass_strategies_more_on_mass", "encroach_more_on_force"))
    enc = max(e["force"]["shares"]["encroaching"] for e in d["policies"].values())
    assert (f"people encroach in {100 * d['human']['force']['shares']['encroaching']:.0f}% of "
            f"their periods there, the agents in at most {100 * enc:.0f}%") in text
    ms, en = c["mass_strategies_more_on_mass"]["belief"], c["encroach_more_on_force"]["belief"]
    ev = d["policies"]["belief"]["mass_vs_force"]["event_share"]
    assert ms["force"] > ms["mass"] and ms["verdict"] == en["verdict"] == "does not hold"
    assert ev["knocking"]["force"] > ev["knocking"]["mass"]
    assert ev["shaking"]["force"] > ev["shaking"]["mass"]
    assert (f"(p = {ms['p']:.2g} for the mass strategies, the smallest that 10,000 permutations "
            f"give)") in text and ms["p"] == round(1 / 10001, 4)
    assert (f"({ms['force']:.2f} of its periods against {ms['mass']:.2f}), knocking and shaking "
            f"most of all (periods in which each holds: knocking {ev['knocking']['mass']:.2f} on "
            f"mass against {ev['knocking']['force']:.2f} on force, shaking "
            f"{ev['shaking']['mass']:.2f} against {ev['shaking']['force']:.2f})") in text
    assert f"(p = {en['p']:.2g}). Neither of the paper's two claims holds" in text


def test_benchmark_planner_mix_and_information_rates_are_the_runs():
    """What docs/humans.md says of the planner's mix on the human task and of the strategy
    that yields the most target bits per second, read from benchmark_strategies.json."""
    d = json.loads((RESULTS / "benchmark_strategies.json").read_text())
    text = DOC.replace("\n", " ")
    c, plan = d["claims"], d["policies"]["planner"]
    ms, en = c["mass_strategies_more_on_mass"]["planner"], c["encroach_more_on_force"]["planner"]
    assert ms["verdict"] == en["verdict"] == "does not hold"
    assert (f"(mass strategies {ms['mass']:.2f} of its periods on mass against {ms['force']:.2f} "
            f"on force, p = {ms['p']:.2g}; encroaching {en['mass']:.2f} against "
            f"{en['force']:.2f}, p = {en['p']:.2g})") in text
    for goal in ("mass", "force"):
        shares = {k: v for k, v in plan[goal]["shares"].items() if k not in ("multiple", "unclear")}
        ranked = sorted(shares, key=shares.get, reverse=True)
        assert ranked[:2] == ["launching", "knocking"], goal
    assert (f"({100 * plan['mass']['shares']['launching']:.0f}% and "
            f"{100 * plan['force']['shares']['launching']:.0f}% of its periods)") in text
    assert (f"makes {plan['mass']['periods_per_game']:.1f} control periods per game and watches "
            f"{100 * plan['mass']['watching_share']:.0f}% of the trial") in text
    mi = c["most_informative"]
    for goal, best, second, third in (("mass", "encroaching", "controlling", "launching"),
                                      ("force", "launching", "knocking", None)):
        rates = mi[goal]["rates"]
        assert sorted(rates, key=rates.get, reverse=True)[:3 if third else 2] == \
            [best, second] + ([third] if third else [])
    m, f = mi["mass"]["rates"], mi["force"]["rates"]
    assert (f"encroaching ({m['encroaching']:.3f} bits/s, then controlling "
            f"{m['controlling']:.3f} and launching {m['launching']:.3f})") in text
    assert f"launching ({f['launching']:.3f}, then knocking {f['knocking']:.3f})" in text
    best = c["best_mix_is_what_agents_do"]
    assert sorted(k for k, v in best["force"].items() if v["verdict"] == "holds") == \
        ["mouse_ppo", "planner", "random"]
    assert best["force"]["belief"]["most_time_in"] == "knocking"
    assert all(v["verdict"] == "does not hold" for v in best["mass"].values())


def test_benchmark_grain_agreement_is_the_runs():
    """The grain agreement docs/humans.md quotes for the human benchmark's discrete games, and
    for physim's own task beside it, read from the runs' strategies.json files."""
    bench = json.loads((RESULTS / "benchmark_strategies.json").read_text())["grain_agreement"]
    own = json.loads((RESULTS.parent / "strategies" / "strategies.json").read_text())
    own = own["grain_agreement"]
    m, f = bench["bramley2018 mass"], bench["bramley2018 force"]
    text = DOC.replace("\n", " ")
    assert (f"{100 * m['primary']:.0f}% of the {m['periods']:,} mass-question periods and "
            f"{100 * f['primary']:.0f}% of the {f['periods']:,} force-question periods (strict "
            f"labels {100 * m['strict']:.0f}% and {100 * f['strict']:.0f}%)") in text
    assert (f"agree on {100 * own['mass']['primary']:.0f}% (mass) and "
            f"{100 * own['force']['primary']:.0f}% (force;") in text
    assert max(m["primary"], f["primary"]) < min(own["mass"]["primary"], own["force"]["primary"])


def test_benchmark_mouse_ppo_claims_are_the_runs():
    """What docs/humans.md says of mouse PPO's strategies on the two questions."""
    d = json.loads((RESULTS / "benchmark_strategies.json").read_text())
    c = d["claims"]
    ms, en = c["mass_strategies_more_on_mass"], c["encroach_more_on_force"]
    assert [k for k, v in ms.items() if v["verdict"] == "holds"] == ["mouse_ppo"]
    assert en["mouse_ppo"]["verdict"] == "does not hold"
    assert sum(e["mass"]["games"] for k, e in d["policies"].items() if k == "mouse_ppo") == 270
    ev = d["policies"]["mouse_ppo"]["mass_vs_force"]["event_share"]
    a, b = ms["mouse_ppo"], en["mouse_ppo"]
    text = " ".join(DOC.split())
    assert (f"it uses the mass strategies more on the mass question ({a['mass']:.2f} of its "
            f"periods against {a['force']:.2f}, p = {a['p']:.2g}), knocking and shaking above all "
            f"(periods in which each holds: knocking {ev['knocking']['mass']:.2f} on mass against "
            f"{ev['knocking']['force']:.2f} on force, shaking {ev['shaking']['mass']:.2f} against "
            f"{ev['shaking']['force']:.2f}), though it launches less there "
            f"({ev['launching']['mass']:.2f} against {ev['launching']['force']:.2f})") in text
    assert (f"it encroaches as little on force as on mass ({b['force']:.3f} against "
            f"{b['mass']:.3f} of its periods, p = {b['p']:.2g})") in text
