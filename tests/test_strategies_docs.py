"""What docs/strategies.md says of its run is the run's: docs/strategies/strategies.json (the
output of ``experiments.strategies`` over every policy's test games) and tables.md, which is
that file's own markdown."""

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDER = ROOT / "docs" / "strategies"
RESULT = json.loads((FOLDER / "strategies.json").read_text())
DOC = (ROOT / "docs" / "strategies.md").read_text()
TEXT = " ".join(DOC.split())  # the prose with its line breaks and indents as single spaces
DISCRETE = ("random", "mlp", "mlp_target", "rqn", "belief", "belief+search", "eig")


def test_tables_are_the_runs_markdown_and_the_docs_rows_are_its():
    from experiments.strategies import markdown

    tables = (FOLDER / "tables.md").read_text()
    assert tables == markdown(RESULT, RESULT["command"])
    rows = set(tables.splitlines())
    results = DOC[DOC.index("## Results"):DOC.index("## What is not measured here")]
    quoted = [line for line in results.splitlines() if line.startswith("| ")
              and not line.startswith(("| claim ", "| mass-focused", "| force-focused",
                                       "| each policy", "| the planner", "| the mix"))]
    assert len(quoted) >= 35  # the two mix tables and the goal table
    for line in quoted:
        assert line in rows, line
    n_mouse = sum(RESULT["policies"]["mouse_ppo"][t]["games"] for t in ("mass", "force"))
    assert n_mouse == 120  # 3 seeds x 20 test games per task
    assert f"over {RESULT['games']:,} games ({RESULT['periods']:,} control periods)" in TEXT


def test_mix_prose_is_the_runs():
    c, pol = RESULT["claims"], RESULT["policies"]
    for goal in ("mass", "force"):
        tv = c["closest_to_people"][goal]["all"]
        ranked = sorted(tv, key=tv.get)
        assert ranked[0] == {"mass": "random_mouse", "force": "mouse_ppo"}[goal]
        assert max(tv, key=tv.get) == "scripted_mouse_far"
    m, f = c["closest_to_people"]["mass"]["all"], c["closest_to_people"]["force"]["all"]
    assert (f"on mass, random mouse actions (TV {m['random_mouse']:.2f}), then random discrete "
            f"actions ({m['random']:.2f}) and the scripted controller with `--aim uncertain` "
            f"({m['scripted_mouse_uncertain']:.2f}); on force, mouse PPO "
            f"({f['mouse_ppo']:.2f}), with every policy between {min(f.values()):.2f} and "
            f"{sorted(f.values())[-2]:.2f} except `scripted_mouse_far` "
            f"({f['scripted_mouse_far']:.2f})") in TEXT
    lk = {t: [pol[p][t]["shares"]["launching"] + pol[p][t]["shares"]["knocking"]
              for p in DISCRETE] for t in ("mass", "force")}
    assert (f"spends {100 * min(lk['mass']):.0f}-{100 * max(lk['mass']):.0f}% of its periods "
            f"launching and knocking on mass and {100 * min(lk['force']):.0f}-"
            f"{100 * max(lk['force']):.0f}% on force") in TEXT
    enc = max(e["force"]["shares"]["encroaching"] for e in pol.values() if "force" in e)
    people = RESULT["human"]["force"]["shares"]["encroaching"]
    assert (f"none encroaches in more than {100 * enc:.0f}% of its periods, where the people "
            f"did in {100 * people:.0f}% on force") in TEXT
    far = [m[p] for p in ("belief", "belief+search", "eig")]
    assert f"on mass ({min(far):.2f}-{max(far):.2f}) than random actions are ({m['random']:.2f})" \
        in TEXT
    info = RESULT["information"]
    rate = {t: {k: v["target_bits_per_s"] for k, v in info[t].items()} for t in info}
    assert (f"{rate['mass']['launching']:.2f} target bits/s on mass and "
            f"{rate['force']['launching']:.2f} on force, ahead of encroaching "
            f"({rate['mass']['encroaching']:.2f}, {rate['force']['encroaching']:.2f}) and knocking "
            f"({rate['mass']['knocking']:.2f}, {rate['force']['knocking']:.2f})") in TEXT
    assert (f"watching yields {rate['mass']['watching']:.2f} and "
            f"{rate['force']['watching']:.2f}") in TEXT


def test_claims_table_is_the_runs():
    c = RESULT["claims"]
    ms, en = c["mass_strategies_more_on_mass"], c["encroach_more_on_force"]
    assert sorted(p for p, v in ms.items() if v["verdict"] == "holds") == ["belief", "eig"]
    assert sorted(p for p, v in en.items() if v["verdict"] == "holds") == \
        ["belief", "belief+search", "eig"]

    def pair(v):
        return f"{v['mass']:.3f} against {v['force']:.3f}"

    def rpair(v):
        return f"{v['force']:.3f} against {v['mass']:.3f}"

    for name, v in (("belief agent", ms["belief"]), ("planner", ms["eig"])):
        assert f"{pair(v)} of its periods, p = {v['p']:.2g}" in TEXT or \
            f"{pair(v)}, p = {v['p']:.2g}" in TEXT, name
    assert f"belief + search ({pair(ms['belief+search'])}, p = {ms['belief+search']['p']:.2g})" \
        in TEXT
    assert f"mouse PPO ({pair(ms['mouse_ppo'])}, p = {ms['mouse_ppo']['p']:.2g})" in TEXT
    for v in (en["belief"], en["belief+search"], en["eig"]):
        assert f"({rpair(v)}, p = {v['p']:.2g})" in TEXT
    assert f"mouse PPO {rpair(en['mouse_ppo'])}, p = {en['mouse_ppo']['p']:.2g}" in TEXT
    tv = {t: c["closest_to_people"][t]["all"] for t in ("mass", "force")}
    assert (f"TV {min(tv['mass'].values()):.2f}-{max(tv['mass'].values()):.2f} on mass and "
            f"{min(tv['force'].values()):.2f}-{max(tv['force'].values()):.2f} on force") in TEXT
    best = c["best_mix_is_what_agents_do"]
    assert c["most_informative"]["mass"]["strategy"] == "launching"
    assert c["most_informative"]["force"]["strategy"] == "launching"
    assert all(best["force"][p]["verdict"] == "holds" for p in DISCRETE)
    assert [p for p in DISCRETE if best["mass"][p]["verdict"] != "holds"] == ["eig"]
    assert best["mass"]["mouse_ppo"]["verdict"] == "holds"
    assert best["force"]["mouse_ppo"]["most_time_in"] == "knocking"
    ts = RESULT["policies"]["eig"]["mass"]["time_shares"]
    assert (f"all but the planner (knocking, {100 * ts['knocking']:.0f}% against "
            f"{100 * ts['launching']:.0f}%) on mass") in TEXT


def test_thresholds_and_grain_prose_are_the_runs():
    d = RESULT["distributions"]
    a, p = "agents (paper world)", "people (recorded)"
    q = {k: (v[a]["quantiles"], v[p]["quantiles"]) for k, v in d.items()}
    rel = q["release speed (m/s), released periods"]
    assert (f"a quarter of the agents' releases are slower than {rel[0]['25']:.2f} m/s (median "
            f"{rel[0]['50']:.2f} m/s); the person's median {rel[1]['50']:.2f} m/s") in TEXT
    fc = q["first puck contact after release (s), within 3 s"]
    assert (f"come by {fc[0]['90']:.2f} s; the person's median is {fc[1]['50']:.2f} s") in TEXT
    gap = q["smallest gap to another target (m)"]
    assert (f"75th percentile of smallest gaps is {gap[0]['75']:.2f} m; the person's median "
            f"{gap[1]['50']:.2f} m") in TEXT
    rg = q["release / grab speed"]
    assert (f"median release / grab speed is {rg[0]['50']:.2f}, the person's "
            f"{rg[1]['50']:.1f}") in TEXT
    rv = q["velocity reversals in a 1 s window"]
    assert (f"90% of the agents' periods have at most {rv[0]['90']:.0f}, the person's at most "
            f"{rv[1]['90']:.0f}") in TEXT
    n = d["grab speed (m/s)"][a]["n"]
    assert f"the agents' {n:,} periods in physim's world" in TEXT
    g = RESULT["grain_agreement"]
    events = [v for t in g.values() for v in t["events"].values()]
    assert (f"the labels agree on **{100 * g['mass']['primary']:.0f}%** of the "
            f"{g['mass']['periods']:,} mass periods and **{100 * g['force']['primary']:.0f}%** of "
            f"the {g['force']['periods']:,} force periods (primary labels; strict: "
            f"{100 * g['mass']['strict']:.0f}%, {100 * g['force']['strict']:.0f}%; per predicate "
            f"{100 * min(events):.0f}-{100 * max(events):.0f}%), all "
            f"{g['mass']['games'] + g['force']['games']} discrete test games") in TEXT
