"""The free-mouse results that docs/mouse.md quotes are the evaluations in
docs/results/games/mouse/ (each folder's eval.jsonl, written by ``experiments.evaluate``; the
PPO runs' config.json beside them)."""

import json
from pathlib import Path

import numpy as np

from experiments.runs import read_jsonl
from experiments.stats import welch

ROOT = Path(__file__).resolve().parents[1]
MOUSE = ROOT / "docs" / "results" / "games" / "mouse"
DOC = (ROOT / "docs" / "mouse.md").read_text()
SEEDS = (0, 1, 2)


def frames(name: str) -> np.ndarray:
    """Interaction frames to 95% of the target entropy per game [20] of one evaluation."""
    return np.array([r["done_frame"] for r in read_jsonl(MOUSE / name / "eval.jsonl")], float)


def p_value(p) -> str:
    """As the docs write p: two significant digits, in exponent form below 0.001."""
    return f"{p:.1e}" if p < 1e-3 else f"{p:#.2g}"


def mean_sd(x) -> str:
    return f"{np.mean(x):.0f} +- {np.std(x, ddof=1):.0f}"


def test_the_ppo_runs_are_the_default_configuration():
    from agents.mouse.ppo import MousePPOConfig

    default = json.loads(MousePPOConfig().to_json())
    for task in ("mass", "force"):
        for s in SEEDS:
            cfg = json.loads((MOUSE / f"mouse_ppo_{task}" / f"seed_{s}" / "config.json").read_text())
            assert cfg == dict(default, task=task, seed=s), (task, s)


def test_results_table_is_the_evaluations():
    cells = {}
    for task in ("mass", "force"):
        rand = frames(f"random_mouse_{task}/seed_0")
        far, unc = frames(f"scripted_far_{task}"), frames(f"scripted_uncertain_{task}")
        ppo = [frames(f"mouse_ppo_{task}/seed_{s}") for s in SEEDS]
        pooled = np.concatenate(ppo)
        cells[task] = dict(
            random=(mean_sd(rand), ""),
            far=(mean_sd(far), p_value(welch(far, rand)["p"])),
            uncertain=(mean_sd(unc), p_value(welch(unc, rand)["p"])),
            seeds=(", ".join(f"{np.mean(x):.0f}" for x in ppo),
                   ", ".join(p_value(welch(x, rand)["p"]) for x in ppo)),
            pooled=(f"**{mean_sd(pooled)}**", f"**{p_value(welch(pooled, rand)['p'])}**"))
    labels = dict(random="random mouse actions (`--model random_mouse --seed 0`)",
                  far="controller, `--aim far`", uncertain="controller, `--aim uncertain`",
                  seeds="PPO, seeds 0, 1, 2", pooled="**PPO, 3 seeds pooled** (60 games)")
    for key, label in labels.items():
        m, f = cells["mass"][key], cells["force"][key]
        row = f"| {label} | {m[0]} | {m[1]} | {f[0]} | {f[1]} |".replace("|  |", "| |")
        assert row in DOC, row


def test_what_to_expect_is_the_evaluations():
    text = DOC.replace("\n  ", " ")
    unc = {t: frames(f"scripted_uncertain_{t}") for t in ("mass", "force")}
    assert (f"no seed beats the controller it starts from ({np.mean(unc['mass']):.0f} and "
            f"{np.mean(unc['force']):.0f} frames; seed 2 on mass ties it)") in text
    for task in ("mass", "force"):
        rand = frames(f"random_mouse_{task}/seed_0")
        ppo = [frames(f"mouse_ppo_{task}/seed_{s}") for s in SEEDS]
        assert welch(np.concatenate(ppo), rand)["p"] < 0.01, task  # "pooled at p < 0.01"
        assert all(welch(x, rand)["p"] < 0.05 for x in ppo), task  # "every seed alone"
        assert all(welch(x, unc[task])["p"] > 0.05 for x in ppo), task  # none beats it
    assert abs(np.mean(frames("mouse_ppo_mass/seed_2")) - np.mean(unc["mass"])) < 2
