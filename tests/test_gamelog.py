"""The frame-log type: validation and the columnar file's round trip."""

import numpy as np
import pytest

from physim.gamelog import GameLog, load_logs, save_logs, simulated_log


def _log(t, seed=0, **kw):
    r = np.random.RandomState(seed)
    return simulated_log(r.rand(t, 4, 2) * 4, r.randn(t, 4, 2), r.rand(t, 2) * 4,
                         r.randint(0, 5, t), np.ones(4), np.zeros((4, 4)), **kw)


def test_round_trip_keeps_every_field(tmp_path):
    logs = [_log(5, 0, task="force", player="P01", condition=3, meta={"answer": "A"}),
            _log(9, 1, world="bramley2018")]
    save_logs(tmp_path / "g.npz", logs)
    back = load_logs(tmp_path / "g.npz")
    assert len(back) == 2
    for a, b in zip(logs, back):
        for f in ("pos", "vel", "cursor", "held", "button", "time_ms", "masses", "forces"):
            np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
        assert (a.task, a.world, a.condition, a.player, a.meta) == (b.task, b.world, b.condition,
                                                                     b.player, b.meta)
    assert back[0].time_ms[3] == pytest.approx(50.0)
    assert list(back[1].button) == list(back[1].held > 0)


def test_bad_logs_are_refused(tmp_path):
    g = _log(4)
    with pytest.raises(ValueError, match="held must lie"):
        GameLog(**{**g.__dict__, "held": np.array([0, 1, 5, 0])})
    with pytest.raises(ValueError, match="vel must have shape"):
        GameLog(**{**g.__dict__, "vel": np.zeros((3, 4, 2))})
    with pytest.raises(ValueError, match="NaN"):
        GameLog(**{**g.__dict__, "pos": np.full((4, 4, 2), np.nan)})
    with pytest.raises(ValueError, match="task"):
        GameLog(**{**g.__dict__, "task": "colour"})
    with pytest.raises(FileNotFoundError):
        load_logs(tmp_path / "none.npz")
    with pytest.raises(ValueError, match="need 0 <= start"):
        g.frames(2, 9)
