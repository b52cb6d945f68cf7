"""Strategies as measurements: the classifier of :mod:`physim.strategies` on every game of a
run, against the people of Bramley et al. (2018).

    python -m experiments.strategies --run DIR [--out OUT] [--permutations N] [--no-grain]
    python -m experiments.strategies --run DIR --gallery N [--out OUT] [--seed S]
    python -m experiments.strategies --run DIR --benchmark [--games 1000]

``--run DIR`` reads every ``games.npz`` below DIR (``experiments.evaluate`` writes one beside
each ``eval.jsonl``; ``experiments.gamelogs`` writes them for older runs; the lab's and the
imported human games are GameLogs too), groups the games by ``player`` and ``task`` (seed:
``meta["seed"]``), and writes into OUT (default ``DIR/strategies``), atomically:

* ``strategies.json``: per policy and task (and per seed), the share of control periods in
  each strategy (primary and strict labels, :mod:`physim.strategies`), the share of control
  time, strategy events per game (periods where each predicate holds), the watching share;
  mass against force per policy by a permutation test over games; target and mismatched bits
  per second spent in each strategy (each action's or window's reward spread over its
  frames; a strategy's frames are its periods and their follow-through); the people's
  shares (the coders' labels of Exp 2, :func:`human_shares`) with the total variation
  distance of every policy's mix to theirs; the agreement of the discrete games' labels with
  the same games at the mouse grain (:func:`grain_agreement`; not with ``--no-grain``); the
  verdict on each of the paper's claims; and, for games whose player was asked both
  questions (the recorded Exp 1 trials), their own table;
* ``strategies.md``: the same as tables; ``strategies.png``: the mixes beside the people's;
  ``distributions.png``: the quantities the thresholds cut, over all periods, with the cuts.

``--gallery N`` renders N random periods of each class (primary label) as GIFs with their
labels into OUT/gallery/ (``<code>_<i>.gif``: the arena, the held puck ringed, its trail, and
the label, policy, task and the predicates that hold), for a person to check, and
``gallery.png``, four frames of the first example of each class.
``--benchmark`` classifies ``--games`` games (the run's, repeated) and prints the time.

No frames of Exp 2 are public, so the classifier's labels cannot be compared with the
coders' period by period: only the shares are compared.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from pathlib import Path
from typing import Optional

import numpy as np

from physim import strategies as S
from physim.gamelog import load_logs

REPO = Path(__file__).resolve().parents[1]
HUMAN_TABLE = REPO / "docs" / "strategies" / "human_exp2.json"
"""The coders' counts per goal and code, derived from Bramley et al.'s exp2_strategy_codes.csv
(shipped, so that the report needs no outside file)."""
GOALS = {"mass": "mass", "relationship": "force"}
TASKS = ("mass", "force", "both")
MASS_STRATEGIES = ("launching", "knocking", "throwing", "shaking")
"""The paper's mass-goal strategies: "throws, launches, shakes and knocks"."""
POLICY_ORDER = ("random", "mlp", "mlp_target", "rqn", "belief", "belief+search", "eig",
                "mouse_ppo", "scripted_mouse_uncertain", "scripted_mouse_far", "random_mouse")


# --- people -------------------------------------------------------------------------------


def human_counts(path) -> dict:
    """Per goal ("mass", "force"): counts of each code (of :data:`physim.strategies.CODES`)
    and the coded time (s) in each, from the coders' CSV (columns question, code, onset_ms,
    offset_ms). The file's 5 periods coded "default" count as unclear."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no coders' file at {path}")
    out = {g: dict(counts={c: 0 for c in S.CODES}, seconds={c: 0.0 for c in S.CODES})
           for g in GOALS.values()}
    letters = dict(zip(S.LETTERS, S.CODES))
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            goal = GOALS.get(row["question"])
            if goal is None:
                raise ValueError(f"{path}: unknown question {row['question']!r}")
            code = letters.get(row["code"], "unclear")
            out[goal]["counts"][code] += 1
            out[goal]["seconds"][code] += (float(row["offset_ms"]) - float(row["onset_ms"])) / 1000
    return out


def human_shares(path=None) -> dict:
    """Per goal: ``periods`` (count), ``shares`` (of periods) and ``time_shares`` (of coded
    time) per code; from the CSV at ``path`` or, by default, the shipped table."""
    if path is None:
        counts = json.loads(HUMAN_TABLE.read_text())["goals"]
    else:
        counts = human_counts(path)
    out = {}
    for goal, c in counts.items():
        n = np.array([c["counts"][k] for k in S.CODES], float)
        sec = np.array([c["seconds"][k] for k in S.CODES], float)
        out[goal] = dict(periods=int(n.sum()), shares=dict(zip(S.CODES, n / n.sum())),
                         time_shares=dict(zip(S.CODES, sec / sec.sum())))
    return out


# --- games --------------------------------------------------------------------------------


def load_games(run: Path) -> list:
    """Every game of every games.npz below ``run``, in path order."""
    files = sorted(Path(run).rglob("games.npz"))
    if not files:
        raise FileNotFoundError(f"no games.npz below {run}")
    logs = []
    for f in files:
        logs += load_logs(f)
    return logs


def reward_density(log, t_max: int) -> tuple[np.ndarray, np.ndarray]:
    """(target, mismatched) bits per frame [t_max]: each step's reward from
    ``meta["segments"]`` spread evenly over its frames (zero where a log has none)."""
    tgt, mis = np.zeros(t_max), np.zeros(t_max)
    seg = log.meta.get("segments")
    if not seg:
        return tgt, mis
    n = int(seg["frames"])
    first = np.asarray(seg["first"], int)
    idx = (first[:, None] + np.arange(n)[None, :]).reshape(-1)
    keep = idx < t_max
    tgt[idx[keep]] = np.repeat(np.asarray(seg["target_bits"], float) / n, n)[keep]
    mis[idx[keep]] = np.repeat(np.asarray(seg["mismatched_bits"], float) / n, n)[keep]
    return tgt, mis


def permutation_p(x, y, n: int = 10000, seed: int = 0) -> float:
    """Two-sided permutation p of mean(x) - mean(y) over the pooled values (n permutations,
    vectorised; the observed split counts as one)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) == 0 or len(y) == 0:
        return float("nan")
    pooled = np.concatenate([x, y])
    obs = abs(x.mean() - y.mean())
    rng = np.random.default_rng(seed)
    perm = rng.permuted(np.tile(pooled, (n, 1)), axis=1)
    diff = np.abs(perm[:, :len(x)].mean(1) - perm[:, len(x):].mean(1))
    return float((1 + np.sum(diff >= obs - 1e-12)) / (n + 1))


def _shares_dict(v) -> dict:
    return {c: round(float(x), 4) for c, x in zip(S.CODES, v)}


def analyse(logs, cfg: S.StrategyConfig = S.StrategyConfig(), permutations: int = 10000,
            human: Optional[dict] = None) -> dict:
    """The whole analysis of the module docstring as a JSON-ready dict."""
    st = S.stack_logs(logs)
    p = S.classify(st, cfg)
    g_count, t_max = st.held.shape
    player = np.array([g.player for g in logs])
    task = np.array([g.task for g in logs])
    seed = np.array([int(g.meta.get("seed", -1)) for g in logs])
    dens = np.stack([np.stack(reward_density(g, t_max)) for g in logs])     # [G, 2, T]
    n_codes = len(S.CODES)
    fl = p.frame_label                                                      # [G, T]
    # per game: periods per primary label, periods with each flag, frames per frame label
    per_game_primary = np.zeros((g_count, n_codes))
    np.add.at(per_game_primary, (p.game, p.primary), 1)
    per_game_strict = np.zeros((g_count, n_codes))
    np.add.at(per_game_strict, (p.game, p.label), 1)
    per_game_flags = np.zeros((g_count, len(S.PREDICATES)))
    np.add.at(per_game_flags, p.game, p.flags.astype(float))
    per_game_ctl_frames = np.zeros((g_count, n_codes))
    np.add.at(per_game_ctl_frames, (p.game, p.primary), p.frames)
    frame_counts = np.stack([(fl == k).sum(1) for k in range(len(S.FRAME_NAMES))], 1)
    bits = np.stack([np.where(fl[:, None, :] == k, dens, 0).sum(-1)
                     for k in range(len(S.FRAME_NAMES))], 1)               # [G, K, 2]
    human = human_shares() if human is None else human

    def block(mask) -> dict:
        n_games = int(mask.sum())
        periods = per_game_primary[mask].sum(0)
        out = dict(games=n_games, periods=int(periods.sum()),
                   periods_per_game=round(float(periods.sum() / max(n_games, 1)), 3),
                   shares=_shares_dict(S.period_shares(np.arange(n_codes), periods)),
                   strict_shares=_shares_dict(S.period_shares(np.arange(n_codes),
                                                              per_game_strict[mask].sum(0))),
                   time_shares=_shares_dict(S.period_shares(np.arange(n_codes),
                                                            per_game_ctl_frames[mask].sum(0))),
                   events_per_game={c: round(float(x), 3) for c, x in
                                    zip(S.PREDICATES, per_game_flags[mask].mean(0))},
                   watching_share=round(float(frame_counts[mask, S.WATCHING].sum()
                                              / max(frame_counts[mask].sum(), 1)), 4))
        return out

    result = dict(config={f: getattr(cfg, f) for f in cfg.__dataclass_fields__},
                  games=g_count, periods=int(len(p.game)), policies={}, human=human)
    players = [x for x in POLICY_ORDER if x in set(player)] + sorted(set(player) - set(POLICY_ORDER))
    for pl in players:
        entry = {}
        for tk in TASKS:
            m = (player == pl) & (task == tk)
            if not m.any():
                continue
            b = block(m)
            b["seeds"] = {int(s): block(m & (seed == s)) for s in sorted(set(seed[m]))}
            goal = human.get(tk)
            if goal is not None:
                hv = [goal["shares"][c] for c in S.CODES]
                b["tv_to_people"] = round(S.total_variation(
                    [b["shares"][c] for c in S.CODES], hv), 4)
                b["tv_to_people_strict"] = round(S.total_variation(
                    [b["strict_shares"][c] for c in S.CODES], hv), 4)
            entry[tk] = b
        # mass against force over games: share of the game's periods in each primary label,
        # and each predicate's events per game
        mm, mf = (player == pl) & (task == "mass"), (player == pl) & (task == "force")
        if mm.any() and mf.any():
            # games with no control period have no mix: they are left out of these tests
            tot = per_game_primary.sum(1, keepdims=True)
            mm, mf = mm & (tot[:, 0] > 0), mf & (tot[:, 0] > 0)
            share_g = per_game_primary / np.maximum(tot, 1)
            flag_share_g = per_game_flags / np.maximum(tot, 1)
            tests = {}
            for j, c in enumerate(S.CODES):
                if c in ("multiple",):
                    continue
                tests[c] = dict(mass=round(float(share_g[mm, j].mean()), 4),
                                force=round(float(share_g[mf, j].mean()), 4),
                                p=round(permutation_p(share_g[mm, j], share_g[mf, j],
                                                      permutations), 5))
            ev = {}
            for j, c in enumerate(S.PREDICATES):
                ev[c] = dict(mass=round(float(flag_share_g[mm, j].mean()), 4),
                             force=round(float(flag_share_g[mf, j].mean()), 4),
                             p=round(permutation_p(flag_share_g[mm, j], flag_share_g[mf, j],
                                                   permutations), 5))
            ms = [S.CODES.index(c) for c in MASS_STRATEGIES]
            mass_mix = share_g[:, ms].sum(1)
            entry["mass_vs_force"] = dict(
                primary_share=tests, event_share=ev,
                mass_strategies=dict(mass=round(float(mass_mix[mm].mean()), 4),
                                     force=round(float(mass_mix[mf].mean()), 4),
                                     p=round(permutation_p(mass_mix[mm], mass_mix[mf],
                                                           permutations), 5)),
                encroaching=tests["encroaching"], games=dict(mass=int(mm.sum()),
                                                             force=int(mf.sum())))
        result["policies"][pl] = entry
    # information per strategy-second, per task, pooled over policies and per policy
    info = {}
    for tk in TASKS:
        m = task == tk
        if not m.any():
            continue
        frames = frame_counts[m].sum(0)
        b = bits[m].sum(0)
        info[tk] = {name: dict(seconds=round(float(frames[k] * cfg.dt), 2),
                               target_bits_per_s=round(float(b[k, 0] / max(frames[k] * cfg.dt,
                                                                            1e-9)), 4)
                               if frames[k] else None,
                               mismatched_bits_per_s=round(float(b[k, 1] / max(
                                   frames[k] * cfg.dt, 1e-9)), 4) if frames[k] else None)
                    for k, name in enumerate(S.FRAME_NAMES)}
        for pl in players:
            mp = m & (player == pl)
            if not mp.any():
                continue
            fr, bb = frame_counts[mp].sum(0), bits[mp].sum(0)
            result["policies"][pl][tk]["bits_per_s"] = {
                name: (round(float(bb[k, 0] / (fr[k] * cfg.dt)), 4) if fr[k] else None)
                for k, name in enumerate(S.FRAME_NAMES)}
    result["information"] = info
    result["claims"] = claims(result)
    return result


def claims(result: dict, alpha: float = 0.05) -> dict:
    """The paper's claims, each "holds" or "does not hold" per policy (rules in the text)."""
    out = dict(mass_strategies_more_on_mass={}, encroach_more_on_force={}, closest_to_people={},
               most_informative={}, best_mix_is_what_agents_do={})
    for pl, e in result["policies"].items():
        t = e.get("mass_vs_force")
        if t is None:
            continue
        ms = t["mass_strategies"]
        out["mass_strategies_more_on_mass"][pl] = dict(
            **ms, verdict="holds" if ms["mass"] > ms["force"] and ms["p"] < alpha
            else "does not hold")
        en = t["encroaching"]
        out["encroach_more_on_force"][pl] = dict(
            **en, verdict="holds" if en["force"] > en["mass"] and en["p"] < alpha
            else "does not hold")
    strategies = list(S.PREDICATES)
    for tk in ("mass", "force"):  # the distance needs no rewards
        tv = {pl: e[tk]["tv_to_people"] for pl, e in result["policies"].items()
              if tk in e and "tv_to_people" in e[tk]}
        if tv:
            pl = min(tv, key=tv.get)
            out["closest_to_people"][tk] = dict(policy=pl, tv=tv[pl], all=tv)
    for tk, info in result.get("information", {}).items():
        rated = {c: info[c]["target_bits_per_s"] for c in strategies
                 if info[c]["target_bits_per_s"] is not None and info[c]["seconds"] >= 5}
        if tk not in ("mass", "force") or not rated or max(rated.values()) <= 0:
            continue  # no goal of the paper's, or games without rewards (recordings)
        best = max(rated, key=rated.get)
        out["most_informative"][tk] = dict(strategy=best, target_bits_per_s=rated[best],
                                           rates=rated)
        out["best_mix_is_what_agents_do"][tk] = {}
        for pl, e in result["policies"].items():
            if tk not in e:
                continue
            ts = {c: e[tk]["time_shares"][c] for c in strategies}
            top = max(ts, key=ts.get)
            out["best_mix_is_what_agents_do"][tk][pl] = dict(
                most_time_in=top, verdict="holds" if top == best else "does not hold")
    return out


def grain_agreement(logs, cfg: S.StrategyConfig = S.StrategyConfig()) -> dict:
    """Per task: how often a discrete game's periods get the same labels when the game is
    replayed at the mouse task's grain (:func:`experiments.gamelogs.regrain`: the same start
    and held pucks, the cursor moving at a constant velocity per 10-frame window to the same
    points) as when it is replayed as played, each in its own world's physics. Keyed by task
    for the "paper" world's discrete games, by "<world> <task>" for another world's."""
    from experiments.gamelogs import regrain
    from physim.recorded import world_preset

    out = {}
    worlds = sorted({g.world for g in logs if g.meta.get("kind") == "discrete"},
                    key=lambda w: (w != "paper", w))
    for world, tk in ((w, t) for w in worlds for t in ("mass", "force")):
        mine = [g for g in logs if g.task == tk and g.world == world
                and g.meta.get("kind") == "discrete"]
        if not mine:
            continue
        same, coarse = regrain(mine, cfg=world_preset(world)[0])
        a, b = S.classify(same, cfg), S.classify(coarse, cfg)
        if len(a.game) != len(b.game):
            raise RuntimeError("regrain changed the periods")
        n = max(len(a.game), 1)
        share = lambda x, y: round(float((x == y).mean()), 4) if len(a.game) else None  # noqa: E731
        out[tk if world == "paper" else f"{world} {tk}"] = dict(
            games=len(mine), periods=int(len(a.game)), primary=share(a.primary, b.primary),
            strict=share(a.label, b.label),
            events={c: round(float((a.flags[:, j] == b.flags[:, j]).sum() / n), 4)
                    for j, c in enumerate(S.PREDICATES)})
    return out


def mix_rows(logs, cfg: S.StrategyConfig = S.StrategyConfig(), key=None,
             human: Optional[dict] = None) -> list[dict]:
    """The classifier's mix of games ``logs`` per group beside the coders' shares: one dict
    per group (``key(log)``, default (world, task), in first-seen order) with ``group``,
    ``world``, ``task``, ``games``, ``players``, ``periods``, ``shares`` and ``strict_shares``
    (of periods, per code) and ``tv`` {goal: total variation distance to the coders' shares of
    that goal} (both goals for a game asked both questions, its own goal otherwise)."""
    logs = list(logs)
    if not logs:
        raise ValueError("mix_rows: no games")
    key = key or (lambda g: (g.world, g.task))
    human = human_shares() if human is None else human
    p = S.classify(logs, cfg)
    groups: dict = {}
    for i, g in enumerate(logs):
        groups.setdefault(key(g), []).append(i)
    rows = []
    for k, idx in groups.items():
        mine = np.isin(p.game, idx)
        shares = S.period_shares(p.primary[mine])
        strict = S.period_shares(p.label[mine])
        task = logs[idx[0]].task
        goals = [task] if task in human else [gl for gl in ("mass", "force") if gl in human]
        tv = {gl: round(S.total_variation(shares, [human[gl]["shares"][c] for c in S.CODES]), 4)
              for gl in goals} if mine.any() else {}
        rows.append(dict(group=list(k) if isinstance(k, tuple) else k,
                         world=logs[idx[0]].world, task=task, games=len(idx),
                         players=len({logs[i].player for i in idx}), periods=int(mine.sum()),
                         shares=_shares_dict(shares), strict_shares=_shares_dict(strict), tv=tv))
    return rows


def mix_lines(rows: list, human: Optional[dict] = None, label=None) -> list[str]:
    """:func:`mix_rows` as a markdown table under the coders' rows (% of periods, primary
    labels; TV to the coders' mix of the goal named)."""
    human = human_shares() if human is None else human
    label = label or (lambda r: " / ".join(map(str, r["group"])) if isinstance(r["group"], list)
                      else str(r["group"]))
    lines = ["| games of | games | players | periods | " + " | ".join(S.LETTERS)
             + " | TV to the coders' mass mix | TV to their force mix |",
             "|---|---|---|---|" + "---|" * len(S.CODES) + "---|---|"]
    for gl in ("mass", "force"):
        h = human.get(gl)
        if h:
            lines.append(f"| **people, {gl} goal (coders, Exp 2)** | | | {h['periods']} | "
                         + " | ".join(_pct(h["shares"][c]) for c in S.CODES) + " | | |")
    for r in rows:
        tv = [f"{r['tv'][gl]:.2f}" if gl in r["tv"] else "" for gl in ("mass", "force")]
        lines.append(f"| {label(r)} | {r['games']} | {r['players']} | {r['periods']} | "
                     + " | ".join(_pct(r["shares"][c]) for c in S.CODES) + " | "
                     + " | ".join(tv) + " |")
    return lines


def people_table(result: dict) -> list[str]:
    """An :func:`analyse` result as one compact markdown table: per goal, the coders' shares,
    then every policy's (primary labels, % of periods) with its total variation distance to
    the coders' and, per goal, the closest policy marked "(closest)"."""
    lines = ["| goal | policy | games | periods | " + " | ".join(S.LETTERS) + " | TV |",
             "|---|---|---|---|" + "---|" * len(S.CODES) + "---|"]
    for tk in ("mass", "force"):
        h = result["human"].get(tk)
        if not h:
            continue
        lines.append(f"| {tk} | **people (coders, Exp 2)** | | {h['periods']} | "
                     + " | ".join(_pct(h["shares"][c]) for c in S.CODES) + " | |")
        best = result["claims"]["closest_to_people"].get(tk, {}).get("policy")
        for pl, e in result["policies"].items():
            b = e.get(tk)
            if not b or "tv_to_people" not in b:
                continue
            name = f"{pl} (closest)" if pl == best else pl
            lines.append(f"| {tk} | {name} | {b['games']} | {b['periods']} | "
                         + " | ".join(_pct(b["shares"][c]) for c in S.CODES)
                         + f" | {b['tv_to_people']:.2f} |")
    return lines


def goal_table(result: dict) -> list[str]:
    """An :func:`analyse` result's mass goal against force goal, per policy played on both: the
    mean per game of the share of periods in the paper's mass strategies and in encroaching,
    with the permutation p and the verdict on each claim, as a markdown table."""
    c = result["claims"]
    lines = ["| policy | mass strategies: mass | force | p | verdict | encroaching: mass | force "
             "| p | verdict |", "|---|---|---|---|---|---|---|---|---|"]
    for pl in c["mass_strategies_more_on_mass"]:
        a, b = c["mass_strategies_more_on_mass"][pl], c["encroach_more_on_force"][pl]
        lines.append(f"| {pl} | {a['mass']:.3f} | {a['force']:.3f} | {a['p']:.3g} | "
                     f"{a['verdict']} | {b['mass']:.3f} | {b['force']:.3f} | {b['p']:.3g} | "
                     f"{b['verdict']} |")
    return lines


# --- report ---------------------------------------------------------------------------------


def _pct(x) -> str:
    return f"{100 * x:.0f}"


def markdown(result: dict, command: str = "", level: int = 1) -> str:
    """The analysis as markdown tables (headings from ``level``)."""
    H = "#" * level
    L = [f"{H} Strategies as measurements", ""]
    if command:
        L += [f"`{command}`", ""]
    L += [f"{result['games']} games, {result['periods']} control periods. Shares are of control "
          "periods (primary labels: the first true predicate in the coders' order; `strict`: "
          "`multiple` where several hold), in %. The people's row is the coders' labels of Bramley "
          "et al.'s Exp 2 (no Exp 2 frames are public, so labels are compared as shares, not "
          "period by period). TV: total variation distance to the people's shares (per seed in "
          "brackets, where there are several).", ""]
    letters = " | ".join(S.LETTERS)
    present = [t for t in TASKS if any(t in e for e in result["policies"].values())]
    for tk in present:
        goal = tk
        L += [f"{H}# {tk.capitalize()} goal" if tk != "both" else
              f"{H}# Both questions (games whose player was asked both, as in Exp 1)", "",
              f"| policy | games | periods / game | {letters} | TV | TV strict | watching |",
              "|---|---|---|" + "---|" * len(S.CODES) + "---|---|---|"]
        h = result["human"].get(goal)
        if h:
            L.append(f"| **people (coders, Exp 2)** | | {h['periods']} periods | "
                     + " | ".join(_pct(h["shares"][c]) for c in S.CODES) + " | | | |")
        for pl, e in result["policies"].items():
            if tk not in e:
                continue
            b = e[tk]
            seeds = b.get("seeds", {})
            tvs = [S.total_variation([v["shares"][c] for c in S.CODES],
                                     [h["shares"][c] for c in S.CODES])
                   for v in seeds.values()] if h and len(seeds) > 1 else []
            spread = f" ({', '.join(f'{x:.2f}' for x in tvs)})" if tvs else ""
            L.append(f"| {pl} | {b['games']} | {b['periods_per_game']:.1f} | "
                     + " | ".join(_pct(b["shares"][c]) for c in S.CODES)
                     + f" | {b.get('tv_to_people', float('nan')):.2f}{spread} | "
                     f"{b.get('tv_to_people_strict', float('nan')):.2f} | "
                     f"{_pct(b['watching_share'])} |")
        L += ["", f"Share of control time ({tk}, %; a period's frames, primary labels):", "",
              f"| policy | {letters} |", "|---|" + "---|" * len(S.CODES)]
        if h and "time_shares" in h:
            L.append("| **people (coders' onset to offset)** | "
                     + " | ".join(_pct(h["time_shares"][c]) for c in S.CODES) + " |")
        for pl, e in result["policies"].items():
            if tk in e:
                L.append(f"| {pl} | " + " | ".join(_pct(e[tk]["time_shares"][c])
                                                   for c in S.CODES) + " |")
        L += ["", f"Strategy events per game ({tk}): periods in which each predicate holds.", "",
              "| policy | " + " | ".join(S.LETTERS[:7]) + " |", "|---|" + "---|" * 7]
        for pl, e in result["policies"].items():
            if tk in e:
                L.append(f"| {pl} | " + " | ".join(f"{e[tk]['events_per_game'][c]:.2f}"
                                                   for c in S.PREDICATES) + " |")
        info = result.get("information", {}).get(tk)
        if info and any((v["target_bits_per_s"] or 0) > 0 for v in info.values()):
            L += ["", f"Bits per second spent in each strategy ({tk} task, all policies "
                  "pooled; a strategy's time is its periods and their follow-through):", "",
                  "| strategy | seconds | target bits / s | mismatched bits / s |",
                  "|---|---|---|---|"]
            for name, v in info.items():
                if v["seconds"]:
                    L.append(f"| {name} | {v['seconds']:.1f} | {v['target_bits_per_s']:.3f} | "
                             f"{v['mismatched_bits_per_s']:.3f} |")
        L.append("")
    ga = result.get("grain_agreement")
    if ga:
        L += [f"{H}# The same discrete games at the mouse grain", "",
              "Each discrete game replayed with the cursor moving at a constant velocity per "
              "10-frame window to the same points (the held pucks as played): the share of "
              "periods whose label is the same.", "",
              "| task | games | periods | primary | strict | " + " | ".join(S.LETTERS[:7]) + " |",
              "|---|---|---|---|---|" + "---|" * 7]
        for tk, e in ga.items():
            L.append(f"| {tk} | {e['games']} | {e['periods']} | {e['primary']:.2f} | "
                     f"{e['strict']:.2f} | " + " | ".join(f"{e['events'][c]:.2f}"
                                                       for c in S.PREDICATES) + " |")
        L.append("")
    L += [f"{H}# Mass goal against force goal (permutation test over games)", "",
          "Per game: the share of its periods whose primary label is launching, knocking, "
          "throwing or shaking (the paper's mass strategies), and encroaching.", "",
          *goal_table(result)]
    c = result["claims"]
    L += ["", "Each predicate's events as a share of the game's periods, mass against force "
          "(mean over games; permutation p):", "",
          "| policy | " + " | ".join(S.PREDICATES[1:6]) + " |", "|---|" + "---|" * 5]
    for pl, e in result["policies"].items():
        t = e.get("mass_vs_force")
        if t:
            L.append(f"| {pl} | " + " | ".join(
                f"{t['event_share'][c]['mass']:.2f} / {t['event_share'][c]['force']:.2f} "
                f"(p {t['event_share'][c]['p']:.2g})" for c in S.PREDICATES[1:6]) + " |")
    L += ["", f"{H}# The paper's claims", ""]
    for tk in ("mass", "force"):
        ci = c["closest_to_people"].get(tk)
        mi = c["most_informative"].get(tk)
        if ci:
            L.append(f"- {tk}: the mix closest to the people's is **{ci['policy']}** "
                     f"(TV {ci['tv']:.2f}).")
        if mi:
            agree = [pl for pl, v in c["best_mix_is_what_agents_do"][tk].items()
                     if v["verdict"] == "holds"]
            L.append(f"- {tk}: the most informative strategy per second is **{mi['strategy']}** "
                     f"({mi['target_bits_per_s']:.2f} target bits/s); the policies that spend "
                     f"most control time in it: {', '.join(agree) if agree else 'none'}.")
    n_hold = sum(v["verdict"] == "holds" for v in c["mass_strategies_more_on_mass"].values())
    n_enc = sum(v["verdict"] == "holds" for v in c["encroach_more_on_force"].values())
    n_all = len(c["mass_strategies_more_on_mass"])
    L += [f"- Mass-focused play throws, launches, shakes and knocks more than force-focused "
          f"play: holds for {n_hold} of {n_all} policies.",
          f"- Force-focused play encroaches more: holds for {n_enc} of {n_all} policies.", ""]
    return "\n".join(L) + "\n"


def figure(result: dict, path: Path) -> None:
    """The mixes (primary period shares) beside the people's, per goal."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from experiments.runs import atomic_write

    fig = Figure(figsize=(10, 4.2), dpi=100)
    FigureCanvasAgg(fig)
    colours = ["#8c564b", "#2ca02c", "#d62728", "#9467bd", "#ff7f0e", "#1f77b4", "#17becf",
               "#7f7f7f", "#c7c7c7"]
    for i, tk in enumerate(("mass", "force")):
        ax = fig.add_subplot(1, 2, i + 1)
        rows = [("people", [result["human"][tk]["shares"][c] for c in S.CODES])]
        rows += [(pl, [e[tk]["shares"][c] for c in S.CODES])
                 for pl, e in result["policies"].items() if tk in e]
        left = np.zeros(len(rows))
        for j, c in enumerate(S.CODES):
            v = np.array([r[1][j] for r in rows])
            ax.barh(np.arange(len(rows)), v, left=left, color=colours[j], label=c)
            left += v
        ax.set_yticks(np.arange(len(rows)), [r[0] for r in rows], fontsize=7)
        ax.invert_yaxis()
        ax.set_xlim(0, 1)
        ax.set_title(f"{tk} goal: share of control periods", fontsize=9)
        ax.tick_params(labelsize=7)
    fig.axes[0].legend(fontsize=6, loc="lower left", ncol=3, bbox_to_anchor=(0, -0.42))
    fig.subplots_adjust(left=0.16, right=0.98, bottom=0.28, wspace=0.55)
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png"))


def distributions(logs, cfg: S.StrategyConfig, path: Path) -> dict:
    """Histograms of the quantities the thresholds cut, over all periods of ``logs``, with the
    cuts marked; the quantiles returned (JSON-ready)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from experiments.runs import atomic_write

    wide = S.classify(logs, S.StrategyConfig(**{**{f: getattr(cfg, f) for f in
                                                    cfg.__dataclass_fields__}, "follow_s": 3.0}))
    p = S.classify(logs, cfg)
    panels = [("release speed (m/s), released periods", p.release_speed[p.released],
               [cfg.throw_speed], np.arange(0, 6.01, 0.2)),
              ("grab speed (m/s)", p.grab_speed, [cfg.control_speed], np.arange(0, 6.01, 0.2)),
              ("release / grab speed", p.speed_ratio, [cfg.control_fraction],
               np.arange(0, 3.01, 0.1)),
              ("first puck contact after release (s), within 3 s", wide.first_contact_s,
               [cfg.follow_s], np.arange(0, 3.01, 0.1)),
              ("smallest gap to another target (m)", p.min_gap, [cfg.contact_gap,
                                                                  cfg.encroach_gap],
               np.arange(-0.2, 1.51, 0.05)),
              ("velocity reversals in a 1 s window", p.reversals.astype(float),
               [cfg.shake_reversals - 0.5], np.arange(-0.5, 10.5, 1))]
    fig = Figure(figsize=(10, 5.5), dpi=100)
    FigureCanvasAgg(fig)
    q = {}
    people = np.array([g.world != "paper" for g in logs])  # recorded and lab games
    groups = [("agents (paper world)", ~people, "#7f7f7f"), ("people (recorded)", people,
                                                             "#ff7f0e")]
    for i, (name, x, cuts, bins) in enumerate(panels):
        ax = fig.add_subplot(2, 3, i + 1)
        who = (p.game[p.released] if i == 0 else wide.game if i == 3 else p.game)
        for label, mask, colour in groups:
            sel = mask[who] & np.isfinite(x)
            if sel.any():
                ax.hist(np.clip(x[sel], bins[0], bins[-1]), bins, color=colour, alpha=0.6,
                        density=True, label=f"{label}, n = {int(sel.sum())}")
        ax.legend(fontsize=5.5)
        x = x[np.isfinite(x)]
        for c in cuts:
            ax.axvline(c, color="#d62728", lw=1.2)
        ax.set_title(name, fontsize=8)
        ax.tick_params(labelsize=7)
        q[name] = {}
        for label, mask, _ in groups:
            v = panels[i][1][mask[who] & np.isfinite(panels[i][1])]
            q[name][label] = dict(n=int(len(v)), quantiles={
                str(k): round(float(u), 3) for k, u in zip(
                    (5, 25, 50, 75, 90, 95), np.percentile(v, (5, 25, 50, 75, 90, 95)))}
                if len(v) else {})
    fig.subplots_adjust(hspace=0.45, wspace=0.3, left=0.06, right=0.98, top=0.93, bottom=0.07)
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png"))
    return q


# --- gallery --------------------------------------------------------------------------------


def gallery(logs, cfg: S.StrategyConfig, n: int, out: Path, seed: int = 0,
            fps: float = 15.0, every: int = 2) -> list:
    """N random periods of each primary class as GIFs in ``out``; the list of files."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Rectangle

    from experiments.render import PUCK_COLOURS, write_video

    p = S.classify(logs, cfg)
    rng = np.random.default_rng(seed)
    out.mkdir(parents=True, exist_ok=True)
    written, sheet = [], []
    for code_i, code in enumerate(S.CODES):
        idx = np.flatnonzero(p.primary == code_i)
        if not len(idx):
            continue
        for j, i in enumerate(rng.choice(idx, size=min(n, len(idx)), replace=False)):
            g = logs[int(p.game[i])]
            a = int(p.grab[i])
            b = min(g.n_frames - 1, int(p.release[i]) + cfg.frames(cfg.follow_s))
            flags = ", ".join(c for c, f in zip(S.PREDICATES, p.flags[i]) if f) or "none"
            title = (f"{code} (strict: {S.CODES[p.label[i]]}); predicates: {flags}\n"
                     f"{g.player}, {g.task} task, condition {g.condition}, puck {p.puck[i]}, "
                     f"frames {a}-{int(p.release[i])} + follow-through")

            def frames():
                fig = Figure(figsize=(6, 4.6), dpi=70)
                FigureCanvasAgg(fig)
                ax = fig.add_axes((0.02, 0.02, 0.96, 0.8))
                for t in list(range(a, b + 1, every)) + [b] * 8:
                    ax.clear()
                    ax.set_xlim(0, 6)
                    ax.set_ylim(0, 4)
                    ax.set_aspect("equal")
                    ax.set_xticks([])
                    ax.set_yticks([])
                    ax.add_patch(Rectangle((0.2, 0.2), 5.6, 3.6, fill=False, lw=2))
                    held = t <= int(p.release[i])
                    trail = g.pos[max(a, t - 20): t + 1]
                    for k in range(4):
                        ax.plot(trail[:, k, 0], trail[:, k, 1], color=PUCK_COLOURS[k], lw=1,
                                alpha=0.5)
                        ring = held and k + 1 == int(p.puck[i])
                        ax.add_patch(Circle(g.pos[t, k], 0.25, facecolor=PUCK_COLOURS[k],
                                            edgecolor="black" if ring else "white",
                                            lw=2.5 if ring else 0.8))
                        ax.text(*g.pos[t, k], str(k + 1), ha="center", va="center",
                                color="white", fontsize=8)
                    if held and np.all(np.isfinite(g.cursor[t])):
                        ax.plot(*g.cursor[t], marker="x", color="black", ms=7)
                    fig.suptitle(title + ("" if held else " [released]"), fontsize=7)
                    fig.canvas.draw()
                    yield np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()

            path = out / f"{code}_{j}.gif"
            if j == 0:  # the first example of each class also goes on the contact sheet
                imgs = list(frames())
                sheet.append((code, [imgs[k] for k in np.linspace(0, len(imgs) - 9, 4)
                                     .astype(int)]))
                write_video(path, iter(imgs), fps)
            else:
                write_video(path, frames(), fps)
            written.append(str(path))
    if sheet:
        _contact_sheet(sheet, out / "gallery.png")
    return written


def _contact_sheet(rows, path: Path) -> None:
    """One row of frames per class (code, [uint8 images]) as one PNG, atomically."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from experiments.runs import atomic_write

    n_col = max(len(r[1]) for r in rows)
    h, w = rows[0][1][0].shape[:2]
    fig = Figure(figsize=(n_col * w / 100, len(rows) * h / 100), dpi=100)
    FigureCanvasAgg(fig)
    for i, (code, imgs) in enumerate(rows):
        for j, img in enumerate(imgs):
            ax = fig.add_axes((j / n_col, 1 - (i + 1) / len(rows), 1 / n_col, 1 / len(rows)))
            ax.imshow(img)
            ax.set_axis_off()
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png"))


# --- the reproduction's stage ----------------------------------------------------------


def reproduce_stage(out: Path, grain: bool = True, permutations: int = 10000) -> Optional[dict]:
    """The strategy stage of ``experiments.reproduce``: classify the test games of every
    policy in ``out`` (the ``games.npz`` beside each eval.jsonl of ``runs/*/seed_*``, their
    ``search/``, ``baselines/<task>_{random,eig}``; runs evaluated before evaluate wrote
    them have none: ``python -m experiments.gamelogs DIR`` writes it) and write
    ``out/strategies/`` (strategies.json, .md, .png, distributions.png). Returns the result
    without its per-seed blocks (for stats.json), or None where there are no games."""
    from experiments import runs
    from experiments.gamelogs import GAMES_FILE

    out = Path(out)
    dirs = sorted(out.glob("runs/*/seed_*")) + sorted(out.glob("runs/*/seed_*/search")) + \
        sorted(d for d in out.glob("baselines/*/seed_*") if "_random_train" not in str(d))
    files = [d / GAMES_FILE for d in dirs if (d / GAMES_FILE).exists()]
    if not files:
        return None
    logs = [g for f in files for g in load_logs(f)]
    cfg = S.StrategyConfig()
    result = analyse(logs, cfg, permutations)
    if grain:
        result["grain_agreement"] = grain_agreement(logs, cfg)
    folder = out / "strategies"
    folder.mkdir(parents=True, exist_ok=True)
    result["distributions"] = distributions(logs, cfg, folder / "distributions.png")
    figure(result, folder / "strategies.png")
    runs.atomic_write_text(folder / "strategies.json", json.dumps(result, indent=1) + "\n")
    runs.atomic_write_text(folder / "strategies.md", markdown(result))
    return {k: ({pl: {t: {f: v for f, v in b.items() if f != "seeds"} if isinstance(b, dict)
                          and "seeds" in b else b for t, b in e.items()}
                 for pl, e in v.items()} if k == "policies" else v)
            for k, v in result.items() if k != "distributions"}


# --- command line ---------------------------------------------------------------------------


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.strategies",
                                 description="Classify the strategies of every game of a run.")
    ap.add_argument("--run", type=Path, required=True, help="a folder with games.npz files below")
    ap.add_argument("--out", type=Path, help="output folder (default RUN/strategies)")
    ap.add_argument("--gallery", type=int, metavar="N", help="render N periods of each class")
    ap.add_argument("--benchmark", action="store_true", help="time the classifier")
    ap.add_argument("--games", type=int, default=1000, help="with --benchmark")
    ap.add_argument("--permutations", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-grain", action="store_true",
                    help="skip replaying the discrete games at the mouse grain")
    args = ap.parse_args(argv)
    from experiments import runs

    if not args.run.is_dir():
        ap.error(f"--run: no folder {args.run}")
    if args.gallery is not None and args.gallery < 1:
        ap.error("--gallery N needs N >= 1")
    if args.permutations < 1 or args.games < 1:
        ap.error("--permutations and --games must be >= 1")
    out = args.out or args.run / "strategies"
    if not args.benchmark:
        runs.check_writable(ap, out)
    try:
        logs = load_games(args.run)
    except (FileNotFoundError, ValueError) as e:
        ap.error(f"--run: {e}")
    cfg = S.StrategyConfig()
    if args.benchmark:
        batch = [logs[i % len(logs)] for i in range(args.games)]
        st = S.stack_logs(batch)
        t0 = time.perf_counter()
        p = S.classify(st, cfg)
        dt = time.perf_counter() - t0
        print(json.dumps(dict(games=len(batch), frames=int(st.valid.sum()), periods=len(p.game),
                              classify_s=round(dt, 3), machine=f"{os.cpu_count()} CPU cores")))
        return 0
    if args.gallery is not None:
        files = gallery(logs, cfg, args.gallery, out / "gallery", args.seed)
        print(json.dumps(dict(gallery=str(out / "gallery"), gifs=len(files))))
        return 0
    result = analyse(logs, cfg, args.permutations)
    if not args.no_grain:
        result["grain_agreement"] = grain_agreement(logs, cfg)
    command = "python -m experiments.strategies " + " ".join(argv if argv is not None
                                                               else sys.argv[1:])
    result["command"] = command
    out.mkdir(parents=True, exist_ok=True)
    result["distributions"] = distributions(logs, cfg, out / "distributions.png")
    figure(result, out / "strategies.png")
    runs.atomic_write_text(out / "strategies.json", json.dumps(result, indent=1) + "\n")
    runs.atomic_write_text(out / "strategies.md", markdown(result, command))
    print(json.dumps(dict(out=str(out), games=result["games"], periods=result["periods"],
                          closest=result["claims"]["closest_to_people"])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
