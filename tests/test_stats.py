"""experiments.stats: the per-condition comparison of two evaluations."""

import json

from experiments import stats


def _rows(done_steps: dict[int, list[int]]) -> list[dict]:
    return [dict(condition=c, done_step=d, target_bits=[1.0] * d, mismatched_bits=[0.5] * d)
            for c, ds in done_steps.items() for d in ds]


def test_by_condition_lists_where_a_needs_fewer_actions():
    a = _rows({0: [3, 4], 1: [5, 5], 2: [6, 8], 3: [2]})      # two seeds, condition 3 once
    b = _rows({0: [4], 1: [5], 2: [6], 4: [9]})
    out = stats.by_condition(a, b)
    assert out["mean_a"] == {"0": 3.5, "1": 5.0, "2": 7.0}
    assert (out["fewer"], out["equal"], out["more"]) == ([0], [1], [2])
    # single games of A against B's mean on their condition: 3 < 4; 4, 5, 5 and 6 equal
    assert (out["games_fewer"], out["games_equal"], out["games"]) == (1, 4, 6)
    assert (out["only_a"], out["only_b"]) == ([3], [4])


def test_the_cli_adds_by_condition_on_request(tmp_path, capsys):
    for name, steps in (("a", {0: [2], 1: [7]}), ("b", {0: [3], 1: [6]})):
        (tmp_path / f"{name}.jsonl").write_text(
            "".join(json.dumps(r) + "\n" for r in _rows(steps)))
    args = [str(tmp_path / "a.jsonl"), str(tmp_path / "b.jsonl")]
    assert stats.main(args) == 0
    assert "by_condition" not in json.loads(capsys.readouterr().out)
    assert stats.main(args + ["--by-condition"]) == 0
    out = json.loads(capsys.readouterr().out)["by_condition"]
    assert (out["fewer"], out["more"]) == ([0], [1])
