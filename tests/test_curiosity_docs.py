"""The numbers docs/curiosity.md quotes are the ones of the curiosity run of record
(docs/results/curiosity: experiments.curiosity's curiosity.json and the games it scored)."""

import json
from pathlib import Path

from agents.curiosity.config import CuriosityConfig
from experiments import curiosity as C

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "curiosity.md").read_text()
RESULTS = ROOT / "docs" / "results" / "curiosity"


def test_summary_is_the_games():
    """curiosity.json's comparison is what its games give (experiments.curiosity.summarize)."""
    ref = json.loads((RESULTS / "curiosity.json").read_text())
    result = C.summarize(RESULTS, ref["seeds"], C.BELIEF_GAMES, C.PREPLAY_PROPOSALS)
    for k in ("tasks", "fidelity", "preplay_cost"):
        assert json.loads(json.dumps(result[k])) == ref[k], k


def test_doc_tables_are_the_runs():
    ref = json.loads((RESULTS / "curiosity.json").read_text())
    lines = C.markdown(ref).splitlines()
    for line in lines:
        if line.startswith("|") or line.startswith("Beats random"):
            assert line in DOC, line
    t = {x["job"]: x for x in ref["timings"]}
    train = max(t[f"curiosity {r}"]["train_s"] for r in ("learning_progress", "prediction_error"))
    text = DOC.replace("\n", " ")
    assert f"in {ref['wall_s'] / 60:.1f} minutes" in text
    assert f"side by side) took {train / 60:.1f} minutes" in text
    pre = [ref["tasks"][t]["learning_progress+preplay"] for t in ("mass", "force")]
    assert (f"needs {pre[0]['done_step']['mean']:.2f} (mass) and {pre[1]['done_step']['mean']:.2f}"
            " (force) actions") in text
    assert f"(p = {pre[0]['vs_belief']['p']:.2g} and {pre[1]['vs_belief']['p']:.2g})" in text
    gap = {t: [ref["tasks"][t][r]["done_step"]["mean"] - ref["tasks"][t]["belief"]["done_step"]["mean"]
               for r in ("prediction_error", "learning_progress")] for t in ("mass", "force")}
    assert (f"on mass by {gap['mass'][0]:.1f} (prediction error) and {gap['mass'][1]:.1f} "
            f"(learning progress) actions, on force by {gap['force'][0]:.1f} and "
            f"{gap['force'][1]:.1f} actions") in text
    assert all(ref["tasks"][t][r]["vs_belief"]["p"] < 0.05 for t in ("mass", "force")
               for r in ("prediction_error", "learning_progress"))


def test_predictor_variants_table_is_the_measurement():
    """docs/curiosity.md's table of predictor variants, and what it says of them, are
    experiments.curiosity_predictor's measurement (predictor_variants.json)."""
    d = json.loads((RESULTS / "predictor_variants.json").read_text())["variants"]
    for name, v in d.items():
        line = (f"| {name} | {v['test_loss']:.2f} | {v['test_loss_latent_at_0']:.2f} | "
                f"{v['coasting_loss']:.2f} | {100 * v['null_progress_share']:.1f}% | "
                f"{v['parameters']:,} |")
        assert line in DOC, line
    best = min(d, key=lambda n: d[n]["test_loss"])
    default = CuriosityConfig()
    assert best == "gated, noise 4" and d[best]["settings"]["noise_var"] == default.noise_var
    assert default.gate and default.hidden == 32
    ungated = [100 * v["null_progress_share"] for n, v in d.items() if n.startswith("ungated")]
    gated = [v["test_loss_latent_at_0"] - v["test_loss"] for n, v in d.items()
             if n.startswith("gated")]
    text = DOC.replace("\n", " ")
    assert f"{min(ungated):.0f}-{max(ungated):.0f}% of a real one's progress" in text
    assert f"by {min(gated):.2f} to +{max(gated):.2f}" in text
