"""The strategy classifier (physim.strategies) on physically simulated synthetic games: one
positive and one negative game for every class, all simulated in one batched rollout
(experiments.gamelogs.simulate), plus batching, bad input and the human table."""

import numpy as np
import pytest

from physim import strategies as S
from physim.gamelog import GameLog, simulated_log
from physim.physics.config import WorldConfig

T = 150  # frames of control per synthetic game (2.5 s)
FAR = {3: (5.0, 3.3), 4: (5.2, 0.7)}  # parking places for pucks a case does not use


def _hold(cursor_fn, start, stop, puck):
    """held [T], cursor [T, 2]: ``puck`` held from step ``start`` to ``stop`` with the cursor
    at cursor_fn(t) (seconds since the grab)."""
    held = np.zeros(T, int)
    cursor = np.full((T, 2), np.nan)
    held[start:stop] = puck
    t = (np.arange(start, stop) - start) / 60.0
    cursor[start:stop] = np.array([cursor_fn(x) for x in t])
    return held, cursor


def _drag(p0, velocity, duration):
    """A cursor from p0 at ``velocity`` (m/s) for ``duration`` s, then still."""
    p0, v = np.asarray(p0, float), np.asarray(velocity, float)
    return lambda t: p0 + v * min(t, duration)


def _case(pos, vel=None, world="paper"):
    pos = {**FAR, **pos}
    p = np.array([pos[k] for k in (1, 2, 3, 4)], float)
    v = np.zeros((4, 2)) if vel is None else np.asarray(vel, float)
    return p, v, world


# name -> (start pos, start vel, world, held, cursor, the predicate that must / must not hold)
CASES = {}


def _add(name, pos, control, flag, expect, vel=None, world="paper"):
    CASES[name] = (*_case(pos, vel, world), *control, flag, expect)


# throwing: a target dragged fast and let go in open space; a fast drag never let go is none
_add("throw", {1: (1.0, 1.0), 2: (3.0, 3.3)}, _hold(_drag((1.0, 1.0), (3.5, 0), 0.35), 0, 30, 1),
     "throwing", True)
_add("fast_drag_no_release", {1: (1.0, 1.0), 2: (3.0, 3.3)},
     _hold(_drag((1.0, 1.0), (3.5, 0), 0.35), 0, T, 1), "throwing", False)
# launching: let go fast at a target it hits; let go slowly at it: no launch
_add("launch", {1: (1.0, 2.0), 2: (3.0, 2.0)}, _hold(_drag((1.0, 2.0), (3.5, 0), 0.25), 0, 20, 1),
     "launching", True)
_add("slow_release", {1: (1.0, 2.0), 2: (3.0, 2.0)},
     _hold(_drag((1.0, 2.0), (1.0, 0), 0.5), 0, 100, 1), "launching", False)
# knocking: a held puck pushed into a target; encroaching: brought within d with no touch
_add("knock", {1: (1.0, 2.0), 2: (2.5, 2.0)}, _hold(_drag((1.0, 2.0), (1.5, 0), 1.2), 0, T - 20, 1),
     "knocking", True)
_add("encroach", {1: (1.0, 2.0), 2: (3.0, 2.0)}, _hold(_drag((1.0, 2.0), (1.0, 0), 1.4), 0, T - 20, 1),
     "encroaching", True)
_add("approach_that_touches", {1: (1.0, 2.0), 2: (2.5, 2.0)},
     _hold(_drag((1.0, 2.0), (1.5, 0), 1.2), 0, T - 20, 1), "encroaching", False)
_add("no_touch_no_knock", {1: (1.0, 2.0), 2: (3.0, 2.0)},
     _hold(_drag((1.0, 2.0), (1.0, 0), 1.4), 0, T - 20, 1), "knocking", False)
# shaking: 2 Hz back and forth; the same swing at 0.3 Hz is slower than the bound
_add("shake", {1: (2.0, 2.0), 2: (4.0, 3.3)},
     _hold(lambda t: (2.0 + 0.3 * np.sin(2 * np.pi * 2.0 * t), 2.0), 0, 100, 1), "shaking", True)
_add("slow_shake", {1: (2.0, 2.0), 2: (4.0, 3.3)},
     _hold(lambda t: (2.0 + 0.3 * np.sin(2 * np.pi * 0.3 * t), 2.0), 0, 100, 1), "shaking", False)
# controlling: a puck moving at 3 m/s grabbed where it is and held still; a resting one: none
_add("control", {1: (1.0, 2.0), 2: (4.0, 3.3)}, _hold(lambda t: (1.25, 2.0), 5, 80, 1),
     "controlling", True, vel=[[3.0, 0.0], [0, 0], [0, 0], [0, 0]])
_add("grab_at_rest", {1: (1.0, 2.0), 2: (4.0, 3.3)}, _hold(lambda t: (1.0, 2.0), 5, 80, 1),
     "controlling", False)
# deconfounding (two-target world): a distractor led away from A and B; in "paper" it is a target
_add("deconfound", {1: (2.0, 2.0), 2: (3.0, 2.0), 3: (2.5, 2.6)},
     _hold(_drag((2.5, 2.6), (0, 0.9), 1.0), 0, 110, 3), "deconfounding", True, world="bramley2018")
_add("target_led_away", {1: (2.0, 2.0), 2: (3.0, 2.0), 3: (2.5, 2.6)},
     _hold(_drag((2.5, 2.6), (0, 0.9), 1.0), 0, 110, 3), "deconfounding", False)
# a distractor thrown in open space is no throw (the target is A or B)
_add("distractor_thrown", {1: (1.0, 3.3), 2: (2.0, 3.3), 3: (1.0, 1.0)},
     _hold(_drag((1.0, 1.0), (3.5, 0), 0.35), 0, 30, 3), "throwing", False, world="bramley2018")


@pytest.fixture(scope="module")
def games():
    """Every case simulated in one batch (one compiled program): name -> GameLog."""
    from experiments.gamelogs import simulate

    names = sorted(CASES)
    pos0 = np.stack([CASES[n][0] for n in names])
    vel0 = np.stack([CASES[n][1] for n in names])
    held = np.stack([CASES[n][3] for n in names])
    cursor = np.stack([CASES[n][4] for n in names])
    g = len(names)
    pos, vel = simulate(WorldConfig(), pos0, vel0, np.ones((g, 4)), np.zeros((g, 4, 4)), held,
                        cursor)
    held_f = np.concatenate([held, np.zeros((g, 1), int)], 1)  # the last state: no step
    cursor_f = np.concatenate([cursor, np.full((g, 1, 2), np.nan)], 1)
    return {n: simulated_log(pos[i], vel[i], cursor_f[i], held_f[i], np.ones(4), np.zeros((4, 4)),
                             world=CASES[n][2], player=n) for i, n in enumerate(names)}


@pytest.fixture(scope="module")
def periods(games):
    return S.classify(list(games.values()))


@pytest.mark.parametrize("name", sorted(CASES))
def test_each_class_positive_and_negative(name, games, periods):
    flag, expect = CASES[name][5], CASES[name][6]
    g = list(games).index(name)
    mine = periods.game == g
    assert mine.sum() == 1, f"{name}: {mine.sum()} periods"
    got = bool(periods.flags[mine, S.PREDICATES.index(flag)][0])
    detail = {q: getattr(periods, q)[mine][0] for q in ("grab_speed", "release_speed", "min_gap",
                                                       "reversals", "first_contact_s", "away")}
    assert got == expect, f"{name}: {flag} = {got}, flags {periods.flags[mine][0]}, {detail}"
    if expect:  # the positive cases do one thing: their strict label is that class
        assert S.CODES[periods.label[mine][0]] == flag, \
            f"{name}: label {S.CODES[periods.label[mine][0]]}, flags {periods.flags[mine][0]}"


def test_frames_and_watching(games, periods):
    """Frames outside a period and its follow-through are watching; padding is PAD; the
    primary label of a period is on its frames."""
    g = list(games).index("knock")
    fl = periods.frame_label[g]
    n = games["knock"].n_frames
    assert (fl[n:] == S.PAD).all()
    p = np.flatnonzero(periods.game == g)[0]
    assert (fl[periods.grab[p] + 1: periods.release[p] + 1] == periods.primary[p]).all()
    assert fl[0] == S.WATCHING


def test_batched_equals_one_by_one(games, periods):
    """A game's periods do not depend on the other games in the batch (padding included)."""
    names = list(games)
    for i in (0, len(names) - 1):
        alone = S.classify([games[names[i]]])
        mine = periods.game == i
        np.testing.assert_array_equal(alone.flags, periods.flags[mine])
        np.testing.assert_array_equal(alone.grab, periods.grab[mine])
        np.testing.assert_allclose(alone.release_speed, periods.release_speed[mine])


def test_bad_input_is_refused(games):
    g = games["knock"]
    with pytest.raises(ValueError, match="unknown world"):
        S.classify([GameLog(**{**g.__dict__, "world": "mars"})])
    with pytest.raises(ValueError, match="no games"):
        S.classify([])
    with pytest.raises(ValueError, match="expected GameLogs"):
        S.classify([{"pos": 1}])
    with pytest.raises(ValueError, match="throw_speed"):
        S.StrategyConfig(throw_speed=-1.0)
    with pytest.raises(ValueError, match="control_fraction"):
        S.StrategyConfig(control_fraction=1.5)
    with pytest.raises(ValueError, match="shapes"):
        S.total_variation([0.5, 0.5], [1.0])


def test_shares_and_distance():
    sh = S.period_shares(np.array([0, 0, 1, 8]))
    assert sh.shape == (len(S.CODES),) and sh[0] == 0.5 and sh[-1] == 0.25
    assert S.period_shares(np.array([0, 1]), weights=np.array([3.0, 1.0]))[0] == 0.75
    assert S.total_variation([1, 0], [0, 1]) == 1.0 and S.total_variation([0.5, 0.5], [0.5, 0.5]) == 0


def test_human_shares_from_the_coders_file():
    """The coders' shares of the README (force goal: encroaching 58% of 903 periods)."""
    from experiments.strategies import human_shares

    h = human_shares()
    assert h["force"]["periods"] == 903 and h["mass"]["periods"] == 1415
    assert round(h["force"]["shares"]["encroaching"], 2) == 0.58
    assert round(h["mass"]["shares"]["throwing"], 2) == 0.23


def test_regrain_replays_as_logged_and_at_the_mouse_grain(games):
    """experiments.gamelogs.regrain: the replay as logged is the game itself; the synthetic
    drags move at constant velocities, so at the mouse grain they keep their labels."""
    from experiments.gamelogs import regrain

    logs = [games[n] for n in ("throw", "launch", "shake")]
    same, coarse = regrain(logs)
    for a, b in zip(logs, same):
        np.testing.assert_array_equal(a.pos, b.pos)
    pa, pb = S.classify(same), S.classify(coarse)
    np.testing.assert_array_equal(pa.label, pb.label)
    assert [S.CODES[x] for x in pa.label] == ["throwing", "launching", "shaking"]


def test_mix_rows_group_the_games_and_measure_the_distance_to_the_coders(games, periods):
    """experiments.strategies.mix_rows: each group's shares are its games' primary labels,
    the TV is to its own goal's coders' mix (both goals for a game asked both questions)."""
    import dataclasses

    from experiments.strategies import human_shares, mix_lines, mix_rows

    logs = [dataclasses.replace(g, task="both" if i % 3 == 0 else ("mass" if i % 3 == 1
                                                                   else "force"))
            for i, g in enumerate(games.values())]
    human = human_shares()
    rows = mix_rows(logs, key=lambda g: (g.world, g.task), human=human)
    assert sum(r["games"] for r in rows) == len(logs)
    assert sum(r["periods"] for r in rows) == len(periods.game)
    for r in rows:
        idx = [i for i, g in enumerate(logs) if (g.world, g.task) == tuple(r["group"])]
        want = S.period_shares(periods.primary[np.isin(periods.game, idx)])
        np.testing.assert_allclose([r["shares"][c] for c in S.CODES], want, atol=1e-4)
        goals = ["mass", "force"] if r["task"] == "both" else [r["task"]]
        assert sorted(r["tv"]) == sorted(goals)
        for gl in goals:
            tv = S.total_variation(want, [human[gl]["shares"][c] for c in S.CODES])
            assert r["tv"][gl] == pytest.approx(tv, abs=1e-4)
    lines = mix_lines(rows, human)
    assert len(lines) == 2 + 2 + len(rows)  # header, the coders' two goals, one per group
    assert lines[2].startswith("| **people, mass goal (coders, Exp 2)** | | | 1415 |")
    with pytest.raises(ValueError, match="no games"):
        mix_rows([])


def test_people_table_names_the_closest_policy(games):
    """experiments.strategies.people_table: the coders' row, then every policy's shares and
    TV per goal, the smallest TV marked "(closest)" (no rewards needed)."""
    import dataclasses

    from experiments.strategies import analyse, people_table

    logs = [dataclasses.replace(g, task="mass" if i % 2 else "force",
                                player="a" if i % 4 < 2 else "b")
            for i, g in enumerate(games.values())]
    result = analyse(logs, permutations=10)
    lines = people_table(result)
    for tk in ("mass", "force"):
        tv = {pl: e[tk]["tv_to_people"] for pl, e in result["policies"].items() if tk in e}
        best = min(tv, key=tv.get)
        assert result["claims"]["closest_to_people"][tk]["policy"] == best
        assert any(line.startswith(f"| {tk} | {best} (closest) |") for line in lines)
        assert any(line.startswith(f"| {tk} | **people (coders, Exp 2)** |") for line in lines)
    assert len(lines) == 2 + 2 + sum(len(e) - ("mass_vs_force" in e)
                                     for e in result["policies"].values())
