"""``report.md``: each figure and statistic of a reproduction beside the paper's.

:func:`render_report` turns the settings of a reproduction, its findings
(:func:`experiments.findings.all_findings`) and the figure files into Markdown. Every verdict
("holds" / "does not hold") follows a rule written next to it, at ALPHA = 0.05.
"""

from __future__ import annotations

import json
from pathlib import Path

from experiments.figures import LABELS, SIDE_BY_SIDE
from experiments.findings import ALPHA, PAPER, PAPER_EASING


def _ms(d: dict, unit: str = "") -> str:
    return f"{d['mean']:.2f} +- {d['sd']:.2f}{unit}"


def _t(w: dict) -> str:
    return f"t = {w['t']:.2f}, p = {w['p']:.3g}"


def _yes(ok: bool) -> str:
    return "**holds**" if ok else "**does not hold**"


def _spread(values) -> str:
    if len(values) < 2:
        return ""
    return f" (seeds: {', '.join(f'{v:.2f}' for v in values)})"


def _section_info(f: dict, tasks, policies) -> list[str]:
    out = ["## Target vs mismatched information (test games)", "",
           f"Paper (RQN): target {PAPER['target_vs_mismatched']['target']}, mismatched "
           f"{PAPER['target_vs_mismatched']['mismatched']}, "
           f"{PAPER['target_vs_mismatched']['test']} (most likely nats).", "",
           "Rule: holds if target > mismatched with p < 0.05 (Welch, games of all seeds "
           "pooled).", "",
           "| task | policy | target bits | mismatched bits | Welch | verdict |",
           "|---|---|---|---|---|---|"]
    for task in tasks:
        for p in policies:
            d = f["tasks"][task]["target_vs_mismatched"].get(p)
            if d is None:
                continue
            ok = d["welch"]["diff"] > 0 and d["welch"]["p"] < ALPHA
            seeds = _spread([s["target"] for s in d["per_seed"]])
            out.append(f"| {task} | {LABELS[p]} | {_ms(d['target'])}{seeds} | "
                       f"{_ms(d['mismatched'])} | {_t(d['welch'])} | {_yes(ok)} |")
    out += ["", "A game ends once 95% of the target entropy (5 bits) is found, so target bits "
            "per game saturate near 4.75 for every policy that gets there; the mismatched "
            "property is what is left to differ.", ""]
    return out


def _section_random(f: dict, tasks, policies) -> list[str]:
    out = ["## Trained agents against random actions (test games)", "",
           f"Paper: {PAPER['vs_random']}. Rule: holds if the policy needs fewer actions to "
           "reach 95% of the target entropy than random, p < 0.05 (Welch, pooled). Bits after "
           "3 actions and bits per game are shown too.", "",
           "| task | policy | actions to 95% | random | Welch | bits after 3 | random | Welch "
           "| bits per game | verdict |", "|---|---|---|---|---|---|---|---|---|---|"]
    for task in tasks:
        for p in policies:
            d = f["tasks"][task]["vs_random"].get(p)
            if d is None:
                continue
            a, b = d["done_step"], d["target_bits_at_3"]
            ok = a["welch"]["diff"] < 0 and a["welch"]["p"] < ALPHA
            out.append(f"| {task} | {LABELS[p]} | {_ms(a['a'])}{_spread(a['a_per_seed'])} | "
                       f"{_ms(a['b'])} | {_t(a['welch'])} | {_ms(b['a'])} | {_ms(b['b'])} | "
                       f"{_t(b['welch'])} | {_ms(d['target_bits']['a'])} | {_yes(ok)} |")
    out.append("")
    return out


def _section_loss(f: dict, tasks, models) -> list[str]:
    out = ["## Training loss (Figure 3c)", "", f"Paper: {PAPER['loss']}. Rule: holds if the "
           "RQN has the lowest mean and the lowest sd of the loss over the last 20% of "
           "training among the models.", "",
           "| task | model | loss, first 10% | loss, last 20% (mean) | loss, last 20% (sd) "
           "| actions per game, last 20% |", "|---|---|---|---|---|---|"]
    for task in tasks:
        loss = f["tasks"][task]["loss"]
        train = f["tasks"][task]["training"]
        for m in models:
            if m in loss:
                out.append(f"| {task} | {LABELS[m]} | {loss[m]['first_mean']:.3f} | "
                           f"{loss[m]['last_mean']:.3f} | {loss[m]['last_sd']:.3f} | "
                           f"{train[m]['steps']:.2f} |")
        if "rqn" in loss and len(loss) > 1:
            ok = all(loss["rqn"]["last_mean"] <= loss[m]["last_mean"] and
                     loss["rqn"]["last_sd"] <= loss[m]["last_sd"] for m in loss)
            out.append(f"| {task} | verdict | | | | {_yes(ok)} |")
    out.append("")
    return out


def _section_behaviour(f: dict, tasks, focus: str) -> list[str]:
    out = ["## Behaviour of the trained agent (Figure 4, test games)", "",
           f"Model: {LABELS[focus]}. Paper: most frequent easing bounce-out (mass) and "
           "cubic-in-out (force); moving chosen more often than staying. Rule: holds if the "
           "paper's easing is our most frequent one; moving holds if more than half of the "
           "actions move the cursor.", "",
           "| task | most frequent easings (count) | paper | verdict | moving fraction | "
           "verdict |", "|---|---|---|---|---|---|"]
    for task in tasks:
        c = f["tasks"][task]["choices"].get(focus)
        if c is None:
            continue
        top = ", ".join(f"{n} ({k})" for n, k in c["top_easings"][:3]) or "none"
        ok = bool(c["top_easings"]) and c["top_easings"][0][0] == PAPER_EASING[task]
        out.append(f"| {task} | {top} | {PAPER_EASING[task]} | {_yes(ok)} | "
                   f"{c['moving_fraction']:.2f} | {_yes(c['moving_fraction'] > 0.5)} |")
    out += ["", "### Distance from the controlled puck to its nearest other puck", "",
            f"Paper: from {PAPER['distance']['start']} to {PAPER['distance']['end']} during "
            f"each control action, {PAPER['distance']['test']}. Rule: holds if the distance at "
            "the end is smaller, p < 0.05 (Welch; the paired test is shown too).", "",
            "| task | policy | control actions | start (m) | end (m) | Welch | paired | "
            "closer | verdict |", "|---|---|---|---|---|---|---|---|---|"]
    rows = [(t, p, d) for t in tasks for p, d in f["tasks"][t]["distance"].items()]
    if "distance_both_tasks" in f:
        rows.append(("both", focus, f["distance_both_tasks"]))
    for task, p, d in rows:
        if "start" not in d:
            out.append(f"| {task} | {LABELS[p]} | {d['n_control_actions']} | | | | | | |")
            continue
        ok = d["welch"]["diff"] > 0 and d["welch"]["p"] < ALPHA
        out.append(f"| {task} | {LABELS[p]} | {d['n_control_actions']} | {_ms(d['start'])} | "
                   f"{_ms(d['end'])} | {_t(d['welch'])} | t = {d['paired']['t']:.2f}, "
                   f"p = {d['paired']['p']:.3g} | {d['closer_fraction']:.2f} | {_yes(ok)} |")
    out.append("")
    return out


def _p(w: dict) -> str:
    return f"{w['p']:.2g}"


def side_by_side_table(f: dict) -> list[str]:
    """The agents beside random and the planner (findings.side_by_side), both tasks."""
    out = ["| task | policy | actions to 95% | p vs random | p vs planner | x planner | "
           "bits after 1 | after 2 | after 3 |", "|---|---|---|---|---|---|---|---|---|"]
    for task, t in f["tasks"].items():
        rows = t.get("side_by_side", {})
        for p in [p for p in SIDE_BY_SIDE if p in rows]:
            r = rows[p]
            b = r["bits_after"]
            cells = [task, LABELS[p], _ms(r["done_step"]) + _spread(r["per_seed"]),
                     _p(r["vs_random"]) if "vs_random" in r else "-",
                     _p(r["vs_eig"]) if "vs_eig" in r else "-",
                     f"{r['ratio_to_eig']:.2f}" if "ratio_to_eig" in r else "-"]
            cells += [f"{b.get(k, b.get(str(k))):.2f}" for k in (1, 2, 3)]  # JSON: str keys
            out.append("| " + " | ".join(cells) + " |")
    return out


def _section_agents(f: dict) -> list[str]:
    out = ["## The agents side by side (test games)", "",
           "Actions to reach 95% of the target entropy (24 when a game times out; mean +- sd "
           "over the test games of all seeds pooled, each seed's mean in brackets), Welch's p "
           "against random actions and against the EIG planner, the mean as a multiple of the "
           "planner's, and the target bits found after the first 1, 2 and 3 actions "
           "(Figure: `figures/agents.png`).", "", *side_by_side_table(f), ""]
    cost = f.get("decision_cost", {})
    if cost:
        searched = all("search_s" in c for c in cost.values())
        out += ["Wall time per decision, one game, timed in one process "
                "(`experiments.decision_cost`, medians): the belief network's forward pass "
                "and argmax" + (", the search policy (network and simulation)"
                                if searched else "") + " against the planner's scoring alone.",
                "", "| task | belief network | planner (K, C) | planner / network |"
                + (" belief + search | planner / search |" if searched else ""),
                "|---|---|---|---|" + ("---|---|" if searched else "")]
        for task, c in cost.items():
            row = (f"| {task} | {c['policy_s'] * 1e3:.3f} ms | {c['planner_s']:.2f} s "
                   f"({c['planner_top_k']}, {c['planner_candidates']}) | {c['ratio']:.0f}x |")
            if searched:
                row += f" {c['search_s'] * 1e3:.1f} ms | {c['search_ratio']:.0f}x |"
            out.append(row)
        out.append("")
    return out


def _wall_line(s: dict) -> str:
    """The call's wall time, saying when its training runs came from an earlier call."""
    train = [t for t in s.get("timings", []) if t.get("job", "").startswith("train")]
    reused = [t for t in train if t.get("train_s") is None]
    line = f"Wall time of this call: {s['wall_s']:.0f} s on {s['machine']}"
    if reused:
        line += (f" ({len(reused)} of {len(train)} training jobs reused from an earlier "
                 "call, not timed here)")
    return line + "  "


def _timing_lines(s: dict) -> list[str]:
    """Every call into the directory, oldest first, with the wall time of its jobs that did
    work (training: train + test games; baselines: their games)."""
    calls = list(s.get("earlier_calls", [])) + [s]
    if len(calls) < 2 and not s.get("timings"):
        return []
    out = ["## Wall time, by call and job", "",
           "| call | wall | jobs that ran (train s + test games s) |", "|---|---|---|"]
    for c in calls:
        done = []
        for t in c.get("timings", []):
            tr, ev = t.get("train_s"), t.get("eval_s") or 0.0
            if tr is None and ev < 1.0:
                continue  # reused, nothing ran
            done.append(f"{t['job']} {tr:.0f} + {ev:.0f}" if tr is not None
                        else f"{t['job']} {ev:.0f}")
        out.append(f"| `{c.get('command', '?')}` | {c.get('wall_s', 0):.0f} s | "
                   f"{'; '.join(done) if done else 'none (all reused)'} |")
    return out + [""]


def _trained_lines(s: dict) -> list[str]:
    """A warning where a run has fewer training episodes than the scale asks for."""
    asked = s.get("episodes_asked", {})
    short = {k: n for k, n in s.get("episodes_trained", {}).items()
             if n < asked.get(k, s["episodes"])}
    if not short:
        return []
    return ["**Partial:** these runs have fewer training episodes than asked for "
            "(episodes of the shortest seed): "
            + ", ".join(f"`{k}` {n}" for k, n in sorted(short.items()))
            + ". Their figures and statistics are those of the checkpoint reached.", ""]


def strategy_section(result) -> list[str]:
    """The strategy stage's tables (experiments.strategies), with its figure; none without."""
    if not result:
        return []
    from experiments.strategies import markdown

    text = markdown(result, level=2).splitlines()
    return text[:2] + ["![strategies](strategies/strategies.png)", "",
                       "Share of control periods per strategy, each policy beside the people's "
                       "(the coders' labels of Bramley et al.'s Exp 2).", ""] + text[2:] + [""]


def humans_section(result) -> list[str]:
    """The human benchmark's section (experiments.human_benchmark.reproduce_stage): people
    against each agent on Bramley et al. (2018)'s task, with its figure; none without."""
    if not result:
        return []
    from experiments.human_benchmark import markdown

    table = result["table"]
    out = ["## People against agents: Bramley et al. (2018)'s task", "",
           f"From the human benchmark in `{result['source']}` (`python -m "
           "experiments.human_benchmark`; docs/humans.md), not played again here: the agents "
           "on the 90 start states of Exp 2's 10 test participants, once per question, 30 s "
           "each, in the `bramley2018` world. An agent's answer is the ideal observer's MAP "
           "answer from that agent's play; the people's is their own judgment (chance 1/3). "
           "Fisher's exact test against the people's answers on the same trials.", "",
           "![humans](humans/human_benchmark.png)", "",
           "Accuracy of the MAP answer (top) and target bits (bottom) over the trial, per "
           "question; dashed: the people's accuracy at 30 s and, in the bits panels, the "
           "observer's bits on the recorded Exp 1 trials of one person where the benchmark "
           "holds them.", "",
           *markdown(table).splitlines(), ""]
    for q, e in table.items():
        above = [a for a, d in e["agents"].items()
                 if d["accuracy"] > d["people_accuracy"] and d["fisher_p_vs_people"] < ALPHA]
        out.append(f"- {q}: people {e['people']['accuracy']:.2f}; more accurate than the "
                   f"people at p < {ALPHA}: {len(above)} of {len(e['agents'])} agents"
                   + (f" ({', '.join(above)})" if above else "") + ".")
    return out + [""]


def render_report(settings: dict, f: dict, figures: dict[str, str]) -> str:
    """Markdown of the whole report. ``settings``: the reproduction's settings and timings;
    ``figures``: name -> relative path of each PNG."""
    tasks = list(f["tasks"])
    models = [m for m in ("mlp", "mlp_target", "rqn", "belief")
              if m in f["tasks"][tasks[0]]["loss"]]
    policies = models + [p for p in ("eig", "random")
                         if p in f["tasks"][tasks[0]]["target_vs_mismatched"]]
    focus = f["focus"]
    s = settings
    out = ["# physim: the paper's results, reproduced", "",
           f"Command: `{s['command']}`  ", _wall_line(s),
           f"Preset `{s['preset']}`, {s['episodes']} training episodes per model and task, "
           f"seeds {s['seeds']}, test split (20 games per seed), EIG planner K = "
           f"{s['planner_top_k']}, {s['planner_candidates']} candidates.", "",
           *_trained_lines(s),
           "Information is in bits (the paper's numbers are most likely nats). Tests are "
           "Welch's t-tests over the test games of all seeds pooled; where several seeds ran, "
           "each seed's mean is listed too. Figures show the mean over seeds with the min-max "
           "band (training) or the mean +- 1 sd over games (test).", "",
           "## Figures", ""]
    captions = dict(
        fig3a="Figure 3a: mass task, target (solid) and mismatched (dashed) bits per training "
              "game and actions per game, EWMA span 10; random = the mean of its games "
              "(training conditions in --full, test conditions in --quick).",
        fig3b="Figure 3b: the same for the force task.",
        fig3c="Figure 3c: training loss of every model.",
        fig3d="Figure 3d: cumulative target bits over the actions of the test games (dotted: "
              "the 95% threshold that ends a game).",
        fig4a="Figure 4a: directions chosen in the test games (stay = 0 in the paper).",
        fig4b="Figure 4b: easing functions chosen, mass task.",
        fig4c="Figure 4c: easing functions chosen, force task.",
        agents="Actions to 95% of the target entropy per policy (mean +- 1 sd over the test "
               "games of all seeds).")
    for name, path in figures.items():
        out += [f"![{name}]({path})", "", captions.get(name, name), ""]
    out += _section_agents(f)
    out += _section_info(f, tasks, policies)
    out += _section_random(f, tasks, [p for p in policies if p != "random"])
    if "mass_vs_force" in f:
        d = f["mass_vs_force"]
        ok = d["welch"]["p"] >= ALPHA
        out += ["## Mass- vs force-focused achieved information", "",
                f"Paper: {PAPER['mass_vs_force']['test']}. Ours ({LABELS[focus]}): mass "
                f"{_ms(d['mass'])} bits, force {_ms(d['force'])} bits, {_t(d['welch'])}: "
                f"{_yes(ok)} (rule: no significant difference, p >= 0.05).", ""]
    out += _section_loss(f, tasks, models)
    out += _section_behaviour(f, tasks, focus)
    out += strategy_section(f.get("strategies"))
    if f.get("curiosity"):  # reproduce --curiosity
        from experiments.curiosity import markdown as curiosity_markdown
        out += curiosity_markdown(f["curiosity"]).splitlines() + [""]
    out += humans_section(f.get("humans"))
    out += _timing_lines(s)
    return "\n".join(out) + "\n"


def agents_table(f: dict) -> str:
    """The agents against random actions and the EIG planner, as a Markdown table: actions to
    95% of the target entropy (mean over the pooled test games) and Welch's p against random,
    per task. ``f``: the findings (``stats.json``)."""
    tasks = list(f["tasks"])
    policies = []
    for task in tasks:
        for p in f["tasks"][task]["vs_random"]:
            if p not in policies:
                policies.append(p)
    policies.sort(key=lambda p: p == "eig")  # the planner last, the agents in their order
    head = "| policy | " + " | ".join(f"{t}: actions to 95% | p vs random" for t in tasks) + " |"
    rows = [head, "|---|" + "---|---|" * len(tasks)]
    random = []
    for task in tasks:
        d = next(iter(f["tasks"][task]["vs_random"].values()), None)
        random.append(f"{d['done_step']['b']['mean']:.2f} | " if d else "- | ")
    rows.append("| random | " + "| ".join(random) + "|")
    for p in policies:
        cells = []
        for task in tasks:
            d = f["tasks"][task]["vs_random"].get(p)
            cells.append("- | -" if d is None else
                         f"{d['done_step']['a']['mean']:.2f} | {d['done_step']['welch']['p']:.2g}")
        rows.append(f"| {LABELS.get(p, p)} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def print_summary(out) -> None:
    """What a reproduction ends with: the report's path and the agents-against-random table."""
    out = Path(out)
    print(f"report: {out / 'report.md'}")
    stats = out / "stats.json"
    if stats.exists():
        print(agents_table(json.loads(stats.read_text())))
