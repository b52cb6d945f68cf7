"""physim against pybox2d 2.3.10 on random scenes (docs/spec.md, section 1: the Box2D frame)."""

import dataclasses

import numpy as np
import pytest

import physim
from experiments.fidelity import scene_errors
from physim.scenes import random_scenes, spread_scenes

CFG = physim.WorldConfig()


def _errors(cfg, sc):
    """Per scene and frame, the largest puck position error against pybox2d: [N, T] metres,
    and whether pybox2d's scene had any contact (or came within 2 cm of one)."""
    errs, ref = scene_errors(cfg, sc)
    allp = np.concatenate([sc.pos[:, None], ref], 1)  # [N, T + 1, 4, 2]
    d = np.linalg.norm(allp[:, :, :, None] - allp[:, :, None], axis=-1)
    d[..., np.arange(4), np.arange(4)] = np.inf
    x0, x1, y0, y1 = cfg.interior
    wall = np.minimum.reduce([allp[..., 0] - x0, x1 - allp[..., 0],
                              allp[..., 1] - y0, y1 - allp[..., 1]])
    contact = ((d.min((1, 2, 3)) <= 2 * cfg.radius + 0.02) |
               (wall.min((1, 2)) <= cfg.radius + cfg.polygon_radius + 0.02))
    return errs, contact


def test_contact_free_scenes_agree_to_0p1mm_every_frame():
    sc = spread_scenes(seed=1, n=64)
    errs, contact = _errors(CFG, sc)
    free = ~contact
    assert free.sum() >= 32, "the generator should give mostly contact-free scenes"
    worst = errs[free].max()
    assert worst < 1e-4, f"contact-free scenes drift {worst:.2e} m from pybox2d"


def test_random_scenes_stay_within_1cm_in_90_percent():
    sc = random_scenes(seed=2, n=160)
    errs, contact = _errors(CFG, sc)
    assert contact.mean() > 0.5, "the random scenes should exercise contacts"
    within = (errs.max(1) < 0.01).mean()
    assert within >= 0.90, f"only {within:.0%} of 40-frame scenes stay within 1 cm"


def test_overlapping_starts_are_separated_like_box2d():
    rng = np.random.default_rng(3)
    sc = random_scenes(seed=3, n=48)
    # push puck 1 onto puck 0 in every scene: a deep overlap at the start
    pos = sc.pos.copy()
    pos[:, 1] = pos[:, 0] + rng.uniform(-0.2, 0.2, (48, 2))
    sc = sc._replace(pos=pos)
    errs, _ = _errors(CFG, sc)
    assert (errs.max(1) < 0.01).mean() >= 0.85


def test_time_of_impact_pass_is_what_makes_bounces_match():
    """A fast puck into a wall: with the TOI pass the bounce matches pybox2d frame by frame;
    without it (max_toi_events=0) it lands late and drifts, as docs/spec.md, section 1, warns."""
    pos = np.array([[1.0, 2.0], [3.0, 3.0], [4.0, 1.0], [5.0, 3.0]])
    vel = np.zeros((4, 2))
    vel[0] = [-7.3, 0.4]
    sc = random_scenes(seed=0, n=1)._replace(
        pos=pos[None], vel=vel[None], masses=np.ones((1, 4)), forces=np.zeros((1, 4, 4)),
        obj=np.zeros(1, np.int64), path=np.full((1, 40, 2), 3.0))
    with_toi, _ = _errors(CFG, sc)
    without, _ = _errors(dataclasses.replace(CFG, max_toi_events=0), sc)
    assert with_toi.max() < 1e-3
    assert without.max() > 1e-2


@pytest.mark.slow
def test_random_scenes_large_sample():
    sc = random_scenes(seed=10, n=1000)
    errs, _ = _errors(CFG, sc)
    assert (errs.max(1) < 0.01).mean() >= 0.90
