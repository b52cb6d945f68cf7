"""The Bramley et al. (2018) preset: its units, hypotheses, conditions, recording format and the
observer over recorded frames."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from physim import bramley, recorded
from physim import observer as O
from physim.gamelog import simulated_log
from physim.hypotheses import code_from_forces
from physim.physics import WorldConfig
from physim.physics.box2d_reference import box2d_rollout
from physim.physics.state import PuckState
from physim.physics.stepper import rollout


N_STEPS = 30  # every rollout here has this length and one world, so they share one program


def test_preset_units_match_their_world_in_box2d():
    """A puck under one known force accelerates as G M_i / d^2 with M = density * pi r^2, and
    physim's preset (masses = densities) follows pybox2d run in their own units."""
    r = bramley.RADIUS
    area = math.pi * r * r
    pos = np.array([[1.0, 2.0], [3.0, 2.0], [5.0, 1.0], [5.0, 3.0]], np.float32)
    vel = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 3.0], [1.0, -1.0]], np.float32)
    dens = np.array([2.0, 1.0, 1.0, 1.0], np.float32)
    forces = bramley.force_matrix([3, 0, 0, 0, 0, -3])  # A and B attract with G = 3
    cursor = np.tile(np.array([[4.0, 1.5]], np.float32), (N_STEPS, 1))  # puck 3 held
    ours = rollout(bramley.WORLD, PuckState(pos=pos, vel=vel), dens, forces, 3, cursor)
    g_accel = 3.0 * (dens[0] * area) / 2.0**2  # on B, towards A
    damped = g_accel * bramley.WORLD.dt / (1 + bramley.WORLD.dt * bramley.WORLD.linear_damping)
    assert float(ours.vel[0, 1, 0]) == pytest.approx(-damped, rel=1e-5)
    assert float(ours.vel[0, 0, 0]) == pytest.approx(damped / 2, rel=1e-5)  # A is twice as heavy
    # the whole preset, the held puck included, against Box2D with body masses and their gain
    theirs = WorldConfig(control_strength=0.2 * area)  # gain 0.2 N s / m on kg masses
    assert theirs.control_gain == pytest.approx(0.2)
    b_pos, _ = box2d_rollout(theirs, pos, vel, dens * area, forces, 3, cursor)
    np.testing.assert_allclose(np.asarray(ours.pos), b_pos, atol=2e-5)
    default_units, _ = box2d_rollout(WorldConfig(), pos, vel, dens, forces, 3, cursor)
    assert np.abs(default_units - b_pos).max() > 1e-3  # the units matter


def test_space_and_question_marginals():
    sp = bramley.space()
    assert (sp.n_masses, sp.n_forces, sp.size) == (3, 729, 2187)
    assert np.array_equal(sp.force_codes, np.arange(729))
    ab = bramley.ab_force_index(np.arange(729))
    assert np.array_equal(np.bincount(ab), [243, 243, 243])
    # the A-B force group is the sign of the (B, A) entry: repel, none, attract
    np.testing.assert_array_equal(np.sign(sp.forces[:, 1, 0]), ab - 1)
    lp = np.full(2187, -math.log(2187), np.float32)
    lp_truth = np.full(2187, -1e9, np.float32)
    h = sp.flat_index(2, 500)  # B heavier, force code 500
    lp_truth[h] = 0.0
    for log_p, heavy, rel in ((lp, 1 / 3, 1 / 3), (lp_truth, None, None)):
        lm, lf = bramley.question_marginals(jnp.asarray(log_p))
        if heavy is not None:
            np.testing.assert_allclose(np.exp(lm), heavy, rtol=1e-5)
            np.testing.assert_allclose(np.exp(lf), rel, rtol=1e-5)
        else:
            assert bramley.MASS_ANSWERS[int(np.argmax(lm))] == "B"
            assert bramley.FORCE_ANSWERS[int(np.argmax(lf))] == bramley.FORCE_ANSWERS[500 // 243]
    with pytest.raises(ValueError, match="masses must be one of"):
        bramley.mass_index([3, 1, 1, 1])


def test_small_space_keeps_both_questions_answers():
    from physim.conditions import named_split, named_world, parse_hypotheses

    sp = bramley.small_space(21)
    assert (sp.n_masses, sp.n_forces, sp.force_classes) == (3, 21, 3)
    codes = bramley.small_force_codes(21)
    assert np.array_equal(sp.force_codes, codes) and np.all(np.diff(codes) > 0)
    # a third of the force matrices under each A-B force, the same other pairs under each
    assert np.array_equal(bramley.ab_force_index(codes), np.repeat([0, 1, 2], 7))
    assert np.array_equal(codes[7:14] - 243, codes[:7])
    assert np.array_equal(bramley.small_space(729).forces, bramley.space().forces)
    # folded truths: the same A-B force and mass relation; a code in the subset maps to itself
    full = bramley.conditions("train").conditions
    space, folded = named_split("bramley2018:small:21", "train")
    assert space.size == 63 and len(folded) == len(full) == 270
    assert np.array_equal(folded.mass_index, full.mass_index)
    assert np.array_equal(bramley.ab_force_index(codes[folded.force_index]),
                          bramley.ab_force_index(full.force_index))
    assert np.array_equal(bramley.fold_force_index(codes, 21), np.arange(21))
    assert named_world("bramley2018:small:21") == bramley.WORLD
    for bad in ("bramley2018:small:20", "bramley2018:small:0", "bramley2018:small:732"):
        with pytest.raises(ValueError, match="multiple of 3"):
            parse_hypotheses(bad)


def test_conditions_and_answers_tables():
    test, train = bramley.conditions("test"), bramley.conditions("train")
    assert (len(test.conditions), len(train.conditions), len(bramley.conditions("all").conditions)) == (90, 270, 360)
    assert set(test.participant) == set(bramley.TEST_PARTICIPANTS)
    assert not set(test.participant) & set(train.participant)
    cs = test.conditions
    assert np.all(cs.masses[:, 2:] == 1) and np.all(np.abs(cs.vel) <= 12)
    np.testing.assert_array_equal(code_from_forces(cs.forces), cs.force_index)
    # frame-1 states as recorded: fast pucks may overlap or sit partly in a wall (docs/humans.md)
    assert np.all((cs.pos > 0) & (cs.pos < [bramley.WORLD.width + 0.2, bramley.WORLD.height + 0.2]))
    # nine worlds per participant: the A-B force crossed with the target masses
    for p in bramley.TEST_PARTICIPANTS:
        k = test.participant == p
        pairs = set(zip(cs.mass_index[k], bramley.ab_force_index(cs.force_index[k])))
        assert len(pairs) == 9
    ans = [a for a in bramley.answers() if not a["practice"]]
    assert len(ans) == 720
    acc = {q: np.mean([a["correct"] for a in ans if a["question"] == q]) for q in ("mass", "force")}
    assert acc["force"] == pytest.approx(0.733, abs=1e-3) and acc["mass"] == pytest.approx(0.617, abs=1e-3)
    with pytest.raises(ValueError, match="unknown split"):
        bramley.conditions("dev")


def _physim_game():
    """A Bramley-world game simulated by physim: puck 2 dragged for N_STEPS frames."""
    cs = bramley.conditions("test").conditions
    i = 4
    cursor = np.tile(np.array([[3.0, 2.0]], np.float32), (N_STEPS + 1, 1))
    traj = rollout(bramley.WORLD, PuckState(pos=cs.pos[i], vel=cs.vel[i]), cs.masses[i],
                   cs.forces[i], 2, cursor[:N_STEPS])
    pos = np.concatenate([cs.pos[i][None], traj.pos])
    vel = np.concatenate([cs.vel[i][None], traj.vel])
    return simulated_log(pos, vel, cursor, np.full(N_STEPS + 1, 2), cs.masses[i], cs.forces[i],
                         task="both", world=bramley.NAME, player="physim")


def test_recording_format_round_trip(tmp_path):
    g = _physim_game()
    bramley.write_recordings(tmp_path / "rec.json", [g])
    bramley.write_truths(tmp_path / "truth.csv", [g])
    (back,) = bramley.read_recordings(tmp_path / "rec.json", tmp_path / "truth.csv")
    for f in ("pos", "vel", "held", "masses", "forces"):
        np.testing.assert_array_equal(getattr(back, f), getattr(g, f))
    np.testing.assert_allclose(back.cursor, g.cursor, atol=1e-6)
    np.testing.assert_allclose(back.time_ms, g.time_ms)
    assert back.world == bramley.NAME
    with pytest.raises(FileNotFoundError):
        bramley.read_recordings(tmp_path / "none.json", tmp_path / "truth.csv")


def test_observer_over_recorded_frames_finds_the_truth():
    g = _physim_game()
    sp = bramley.space()
    score = recorded.score_log(bramley.WORLD, O.ObserverConfig(), sp, g)
    assert score.log_likelihood.shape == (3, 2187) and list(score.frames) == [0, 10, 20, 30]
    # the record came from physim itself: the truth replays every window (fresh solver state
    # aside) and holds the largest posterior
    assert score.truth == sp.flat_index(int(bramley.mass_index(g.masses)),
                                        int(code_from_forces(g.forces)))
    assert int(np.argmax(score.log_posterior[-1])) == score.truth
    assert score.log_likelihood[:, score.truth].min() > -1e-3
    lm, lf = bramley.question_marginals(score.log_posterior)
    h0 = -np.sum(np.exp(lm[0]) * lm[0]) / math.log(2)
    h3 = -np.sum(np.exp(lm[-1]) * lm[-1]) / math.log(2)
    assert h0 == pytest.approx(math.log2(3), rel=1e-5) and h3 < h0
    bad = simulated_log(g.pos[:8], g.vel[:8], g.cursor[:8], g.held[:8], g.masses, g.forces)
    with pytest.raises(ValueError, match="needs more than 10 frames"):
        recorded.score_log(bramley.WORLD, O.ObserverConfig(), sp, bad)


def test_frame_csv_round_trip_and_scoring_table(tmp_path):
    from experiments.score_humans import TRIAL_COLUMNS, report_lines, score_games
    from physim.gamelog_csv import read_csv_logs, write_csv_logs

    g = _physim_game()
    g = type(g)(**{**g.__dict__, "meta": {"answers": {"mass": "B", "force": "attract"},
                                         "confidence": {"mass": 80.0, "force": 20.0}}})
    write_csv_logs(tmp_path / "games.csv", [g], ["trial-1"])
    (back,) = read_csv_logs(tmp_path / "games.csv")
    for f in ("pos", "vel", "cursor", "held", "button", "time_ms", "masses", "forces"):
        np.testing.assert_array_equal(getattr(back, f), getattr(g, f))
    assert back.meta["answers"] == g.meta["answers"] and back.world == bramley.NAME
    trials, windows = score_games([back])
    (row,) = trials
    assert set(row) == set(TRIAL_COLUMNS) and len(windows) == 4
    truth = bramley.QUESTIONS["mass"][int(bramley.mass_index(g.masses))]
    assert row["mass_truth"] == truth and row["mass_answer"] == "B"
    assert row["mass_answer_correct"] == float(truth == "B")
    assert row["mass_map"] == truth and row["mass_p_truth"] > 1 / 3 and row["mass_bits_end"] > 0
    assert windows[0]["mass_entropy"] == pytest.approx(math.log2(3), rel=1e-5)
    assert any("bramley2018 | mass | 1 | 1 |" in line for line in report_lines(trials))
    # a broken file names its problem
    text = (tmp_path / "games.csv").read_text().splitlines()
    (tmp_path / "bad.csv").write_text("\n".join([text[0].replace(",held,", ",grip,")] + text[1:]))
    with pytest.raises(ValueError, match="missing columns"):
        read_csv_logs(tmp_path / "bad.csv")
    (tmp_path / "gap.csv").write_text("\n".join(text[:3] + text[4:]))
    with pytest.raises(ValueError, match="consecutive"):
        read_csv_logs(tmp_path / "gap.csv")


def test_human_benchmark_tables_from_game_arrays():
    """The benchmark's bookkeeping on made-up game arrays (no physics): answers, bits at
    5/10/30 s, accuracy against the people's, and the people's rows of the same trials."""
    from experiments import human_benchmark as hb

    n, steps = 3, bramley.N_ACTIONS
    frames = hb.PASSIVE_FRAMES + 40 * np.arange(steps + 1)
    lq = np.log(np.full((n, steps + 1, 3), 1 / 3))
    truth = np.array([1, 2, 0])
    lq[0, 10:] = np.log([0.01, 0.98, 0.01])     # right from row 10 (440 frames, 7.3 s)
    lq[1, :] = np.log(1 / 3)                       # nothing learned: argmax 0, wrong
    lq[2, 20:] = np.log([0.98, 0.01, 0.01])      # certain from row 20 (840 frames)
    games = dict(log_mass=lq, log_force=lq, target_bits=np.zeros((n, steps)),
                 mismatched_bits=np.full((n, steps), 0.01), frames=frames,
                 truth_mass=truth, truth_force=truth)
    trials = bramley.conditions("test")
    rows = hb.game_rows("random", "mass", 0, games, trials.participant, trials.world_id)
    assert [r["correct"] for r in rows] == [1, 0, 1]
    assert rows[0]["answer"] == "same" and rows[2]["answer"] == "A" and rows[1]["truth"] == "B"
    h = lambda p: -sum(x * math.log2(x) for x in p)  # noqa: E731
    gain = math.log2(3) - h([0.98, 0.01, 0.01])
    assert rows[0]["bits_5s"] == 0 and rows[0]["bits_10s"] == pytest.approx(gain, rel=1e-6)
    assert rows[2]["bits_10s"] == 0 and rows[2]["bits_30s"] == pytest.approx(gain, rel=1e-6)
    assert rows[0]["mismatched_bits_30s"] == pytest.approx(0.01 * steps)
    assert rows[0]["correct_over_time"][9] == 0 and rows[0]["correct_over_time"][10] == 1
    people = hb.people_rows(3)
    assert [len(people[q]) for q in ("mass", "force")] == [3, 3]
    table = hb.summarise(rows, 3)
    a = table["mass"]["agents"]["random"]
    assert a["n"] == 3 and a["accuracy"] == pytest.approx(2 / 3)
    p_acc = np.mean([c for _, _, c in people["mass"]])
    assert table["mass"]["people"]["accuracy"] == pytest.approx(p_acc)
    assert 0 < a["fisher_p_vs_people"] <= 1 and a["people_n"] == 3
    assert a["people_accuracy"] == pytest.approx(p_acc)  # the same three trials
    assert "| mass | random | 3 | 0.67 |" in hb.markdown(table)
    fewer = hb.summarise(rows[:2], 3)["mass"]["agents"]["random"]
    assert fewer["people_n"] == 2 and fewer["n"] == 2
    # the curves: the mean over games after the passive window and each action
    c = a["curves"]
    assert len(c["time_s"]) == steps + 1 and c["time_s"][0] == pytest.approx(40 / 60, abs=1e-4)
    # game 2's uniform start already argmaxes to its truth (A); game 0 is right from row 10
    assert c["accuracy"][9] == pytest.approx(1 / 3, abs=1e-4)
    assert c["accuracy"][10] == pytest.approx(2 / 3, abs=1e-4) == c["accuracy"][20]
    assert c["bits"][-1] == pytest.approx(2 * gain / 3, abs=1e-4)


def test_human_benchmark_report_section_reads_a_benchmark(tmp_path):
    """reproduce --humans: the section is drawn from a benchmark's human_benchmark.json (its
    table and curves, or a table's own points where it has no curves), with the people's
    recorded bits where it holds them; a folder without one, or a table without both
    questions, is refused."""
    import json as _json

    import pandas as pd

    from experiments import human_benchmark as hb
    from experiments.report import humans_section

    n, steps = 4, bramley.N_ACTIONS
    frames = hb.PASSIVE_FRAMES + 40 * np.arange(steps + 1)
    lq = np.log(np.full((n, steps + 1, 3), 1 / 3))
    truth = np.array([0, 1, 2, 0])
    lq[:, 5:] = np.log(0.01)
    lq[np.arange(n), 5:, truth] = np.log(0.98)  # every game right from row 5
    games = dict(log_mass=lq, log_force=lq, target_bits=np.zeros((n, steps)),
                 mismatched_bits=np.zeros((n, steps)), frames=frames, truth_mass=truth,
                 truth_force=truth)
    trials = bramley.conditions("test")
    rows = [r for q in ("mass", "force")
            for r in hb.game_rows("random", q, 0, games, trials.participant, trials.world_id)]
    table = hb.summarise(rows, n)
    # the people's bits from a score_humans windows table: two games, entropy falling
    win = pd.DataFrame([dict(game=g, frame=f, time_s=f / 60, mass_entropy=1.5 - 0.001 * f * (g + 1),
                             force_entropy=1.5, mass_p_truth=0.5, force_p_truth=0.5)
                        for g in (0, 1) for f in range(0, 2000, 10)])
    win.to_csv(tmp_path / "windows.csv", index=False)
    people = hb.people_curves(tmp_path / "windows.csv")
    assert people["mass"]["games"] == 2 and people["mass"]["time_s"][-1] == pytest.approx(30.0)
    assert people["mass"]["bits"][-1] == pytest.approx(0.001 * 1800 * 1.5, abs=1e-3)
    assert people["force"]["bits"][-1] == 0
    with pytest.raises(ValueError, match="not a score_humans windows table"):
        win.drop(columns="force_entropy").to_csv(tmp_path / "bad.csv", index=False)
        hb.people_curves(tmp_path / "bad.csv")
    src = tmp_path / "bench"
    src.mkdir()
    (src / "human_benchmark.json").write_text(_json.dumps(dict(games=n, table=table,
                                                               people_recorded=people)))
    result = hb.reproduce_stage(tmp_path / "out", src)
    assert (tmp_path / "out" / "humans" / "human_benchmark.png").stat().st_size > 10_000
    assert "curves" not in result["table"]["mass"]["agents"]["random"]
    assert result["people_recorded"]["mass"]["games"] == 2
    text = "\n".join(humans_section(result))
    for line in hb.markdown(table).splitlines():
        assert line in text
    assert "![humans](humans/human_benchmark.png)" in text
    acc = table["mass"]["agents"]["random"]
    above = acc["accuracy"] > acc["people_accuracy"] and acc["fisher_p_vs_people"] < 0.05
    assert f"at p < 0.05: {int(above)} of 1 agents" in text
    assert humans_section(None) == []
    with pytest.raises(FileNotFoundError, match="no human_benchmark.json"):
        hb.reproduce_stage(tmp_path / "out", tmp_path / "nowhere")
    # a table written without curves is drawn from its own points; one question alone is refused
    del table["force"]["agents"]["random"]["curves"]
    (src / "human_benchmark.json").write_text(_json.dumps(dict(games=n, table=table)))
    (tmp_path / "out" / "humans" / "human_benchmark.png").unlink()
    points = hb.reproduce_stage(tmp_path / "out", src)
    assert (tmp_path / "out" / "humans" / "human_benchmark.png").stat().st_size > 10_000
    assert points["table"]["force"] == result["table"]["force"]
    one = dict(games=n, table={"mass": table["mass"]})
    (src / "human_benchmark.json").write_text(_json.dumps(one))
    with pytest.raises(ValueError, match="both questions"):
        hb.reproduce_stage(tmp_path / "out", src)


@pytest.mark.slow
def test_human_benchmark_logs_are_the_games_played():
    """The benchmark's frame logs (human_benchmark.game_logs, through experiments.gamelogs)
    are its games: the first two discrete games played again through PhysimEnv.step, action
    by action, give the logged frames; the logs carry the preset's world and the rewards."""
    from experiments import gamelogs
    from experiments import human_benchmark as hb

    env = bramley.make_env("force", "test", kind="discrete")
    acts = np.random.default_rng(0).integers(0, 645, size=(2, 5))
    games = dict(actions=acts, held=acts % 5, target_bits=np.full((2, 5), 0.1),
                 mismatched_bits=np.zeros((2, 5)), kind="discrete", env=env)
    logs = hb.game_logs("random", "force", 3, games)
    assert [g.world for g in logs] == [bramley.NAME] * 2 and logs[0].meta["seed"] == 3
    assert logs[0].n_frames == 40 + 5 * 40 + 1 and logs[0].task == "force"
    assert logs[0].meta["segments"]["target_bits"] == pytest.approx([0.1] * 5)
    rows = [dict(condition=i, actions=[int(a) for a in acts[i]]) for i in range(2)]
    check = gamelogs.check_replay(env, rows, logs, 2)
    assert check["max_position_error_m"] < 1e-5 and check["max_speed_error_m_s"] < 1e-4


def test_answers_in_the_papers_world_are_text_and_judged_as_written():
    from experiments.score_humans import _correct, answer_text, world_preset

    w = world_preset("paper")
    truth = 3
    label = w.answer_label("mass", truth)
    assert label == answer_text(w.space.masses[truth]) and isinstance(label, str)
    assert _correct(w, "mass", list(w.space.masses[truth]), w.answer_index("mass", list(w.space.masses[truth])), truth) == 1.0
    outside = [1.0, 1.0, 1.0, 1.0]  # not one of the 32 mass vectors
    assert w.answer_index("mass", outside) == -1
    assert _correct(w, "mass", outside, -1, truth) == 0.0
    assert np.isnan(_correct(w, "mass", None, -1, truth))
    assert answer_text([1, 2.5, -3]) == "1 2.5 -3" and answer_text("A") == "A"
    with pytest.raises(ValueError, match="unknown world preset"):
        world_preset("mars")


def test_people_against_agents_report_reads_runs_and_the_benchmark(tmp_path):
    import json as _json

    from experiments.score_humans import agent_rows, people_against_agents

    run = tmp_path / "run" / "seed_0"
    run.mkdir(parents=True)
    (run / "config.json").write_text(_json.dumps({"task": "force", "model": "belief"}))
    (run / "eval.jsonl").write_text(_json.dumps({"target_bits": [2.0, 2.0, 0.9]}) + "\n")
    bench = tmp_path / "bench"
    bench.mkdir()
    bits = [0.0] + [0.5] * 10 + [1.58] * 34  # 44 discrete actions after the passive window
    (bench / "games.jsonl").write_text(_json.dumps(
        {"agent": "random", "question": "mass", "bits_over_time": bits}) + "\n")
    rows = {r["player"]: r for r in agent_rows([tmp_path / "run", bench])}
    # physim's world: action k ends at frame 40 + 40 k; 4.9 bits >= 95% of 5 at the third
    assert rows["belief"]["frames_to_95"] == 160 and rows["belief"]["bits_5s"] == pytest.approx(4.9)
    assert rows["random"]["frames_to_95"] == 40 + 40 * 11 and rows["random"]["bits_5s"] == 0.5
    players = [dict(world="bramley2018", task="mass", mass_bits_end=1.5, mass_frames_to_95=600.0,
                    mass_bits_5s=0.2, mass_bits_10s=1.5, mass_bits_30s=1.5, force_bits_end=np.nan)]
    lines = people_against_agents(players, list(rows.values()))
    assert "| bramley2018 | mass | players (scored games) | 1 | 1.00 | 600 | 0.20 | 1.50 | 1.50 |" in lines
    assert any(line.startswith("| paper | force | belief | 1 | 1.00 | 160 |") for line in lines)
    with pytest.raises(SystemExit, match="no games.jsonl or eval.jsonl"):
        agent_rows([tmp_path / "nothing"])
