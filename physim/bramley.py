"""The task of Bramley, Gerstenberg, Tenenbaum & Gureckis (2018), Exp 2, as a physim preset.

"Intuitive experimentation in the physical world", Cognitive Psychology 105, 9-38. The
people whom the paper compares its agents with played this task (docs/humans.md).

* **World** (:data:`WORLD`): physim's box, pucks, walls and cursor law, in their units. Their
  masses 1 and 2 were Box2D *densities* (a body's mass is density x pi r^2) and their force
  G M_i M_j / r^2 acted on those body masses. Written with mass = density, that is physim's
  law with ``force_scale = pi r^2`` (G = 3 becomes 0.589). The cursor's pull already matches:
  the 1 / (pi r^2) in physim's impulse is the same conversion.
* **Pucks**: A = puck 1 and B = puck 2 are the targets; pucks 3 and 4 are distractors of mass 1.
* **Hypotheses** (:func:`space`): the (A, B) masses (1, 1), (2, 1), (1, 2) with distractors
  1, times all 3^6 force settings in {-3, 0, 3} (physim's force codes 0..728, in code order):
  3 x 729 = 2,187 hypotheses.
* **Questions** (:func:`question_marginals`): which is heavier (``MASS_ANSWERS``: A, same,
  B; the mass index itself) and how A and B relate (``FORCE_ANSWERS``: repel, none, attract;
  the most significant force-code digit, pair (B, A), so ``force_index // 243``).
* **Trials**: 30 s (``N_FRAMES`` = 1,800 frames at 60 Hz), from each trial's recorded frame-1
  state, velocities up to 10 m/s.
* **Conditions** (:func:`conditions`): Exp 2's 360 start states (40 participants x 9 worlds;
  each was played twice, once per question) with their truths, from the table
  ``physim/data/bramley2018_conditions.csv``; people's answers are in
  ``bramley2018_answers.csv``. Split by participant: P01-P30 train, P31-P40 test.

Everything here is host-side numpy; arrays go into jitted code through ``jnp.asarray``.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from physim.conditions import ConditionSet, make_condition_set
from physim.hypotheses import (N_FORCE_CODES, N_PUCKS, HypothesisSpace, code_from_forces,
                               forces_from_code)
from physim.observer import marginals
from physim.physics.config import WorldConfig

NAME = "bramley2018"
RADIUS = 0.25
WORLD = WorldConfig(force_scale=math.pi * RADIUS**2)
N_FRAMES = 1800
PIXELS_PER_METRE = 100.0
MASS_VECTORS = ((2.0, 1.0, 1.0, 1.0), (1.0, 1.0, 1.0, 1.0), (1.0, 2.0, 1.0, 1.0))
MASS_ANSWERS = ("A", "same", "B")
FORCE_ANSWERS = ("repel", "none", "attract")
QUESTIONS = {"mass": MASS_ANSWERS, "force": FORCE_ANSWERS}
# lf1..lf6 of the authors' files: the pairs (A,B), (A,3), (A,4), (B,3), (B,4), (3,4), 0-based
LF_PAIRS = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
_AB_GROUP = N_FORCE_CODES // 3  # 243 force codes per A-B force value
TRAIN_PARTICIPANTS = tuple(f"P{i:02d}" for i in range(1, 31))
TEST_PARTICIPANTS = tuple(f"P{i:02d}" for i in range(31, 41))
SPLITS = ("train", "test", "all")
DATA_DIR = os.path.join(os.path.dirname(__file__), "data")
CONDITIONS_FILE = os.path.join(DATA_DIR, "bramley2018_conditions.csv")
ANSWERS_FILE = os.path.join(DATA_DIR, "bramley2018_answers.csv")
CITATION = ("Bramley, N. R., Gerstenberg, T., Tenenbaum, J. B., & Gureckis, T. M. (2018). "
            "Intuitive experimentation in the physical world. Cognitive Psychology, 105, 9-38.")


def space() -> HypothesisSpace:
    """The 2,187 hypotheses: 3 mass vectors ([3, 4], in ``MASS_ANSWERS`` order) x 729 force
    matrices ([729, 4, 4], force codes 0..728)."""
    return HypothesisSpace(masses=np.array(MASS_VECTORS, np.float32),
                           forces=forces_from_code(np.arange(N_FORCE_CODES)),
                           force_classes=len(FORCE_ANSWERS))


SMALL_PREFIX = NAME + ":small:"
"""Hypothesis-space names ``"bramley2018:small:F"`` name :func:`small_space` (F force matrices)."""


def small_force_codes(n_force: int, seed: int = 0) -> np.ndarray:
    """The force codes [n_force] of :func:`small_space`: ``n_force / 3`` settings of the other
    five pairs, drawn without replacement from their 243 (seeded), under each A-B force, in
    code order. ValueError unless n_force is a multiple of 3 in 3..729."""
    if isinstance(n_force, bool) or not isinstance(n_force, (int, np.integer)) or not (
            3 <= n_force <= N_FORCE_CODES and n_force % 3 == 0):
        raise ValueError(f"n_force must be a multiple of 3 in 3..{N_FORCE_CODES}, got "
                         f"{n_force!r}")
    rest = np.sort(np.random.RandomState(seed).choice(_AB_GROUP, n_force // 3, replace=False))
    return (np.arange(3)[:, None] * _AB_GROUP + rest[None, :]).reshape(-1)


def small_space(n_force: int, seed: int = 0) -> HypothesisSpace:
    """A subset of :func:`space` to train on quickly (as ``small:MxF`` is of the reference
    space): the 3 mass vectors x the ``n_force`` force matrices of :func:`small_force_codes`,
    a third of them under each A-B force, so both questions and their answers are the full
    space's. ``small_space(729)`` is :func:`space`."""
    return HypothesisSpace(masses=np.array(MASS_VECTORS, np.float32),
                           forces=forces_from_code(small_force_codes(n_force, seed)),
                           force_classes=len(FORCE_ANSWERS))


def fold_force_index(force_index, n_force: int, seed: int = 0) -> np.ndarray:
    """Indices into :func:`small_space`'s force matrices of full-space force indices [...]:
    the same A-B force, and the same setting of the other five pairs where the subset has
    it, else the subset's setting number (other-pair code mod n_force / 3). So a truth
    folded into the small space keeps both questions' answers."""
    codes = small_force_codes(n_force, seed)
    k = n_force // 3
    f = np.asarray(force_index, np.int64)
    ab, rest = f // _AB_GROUP, f % _AB_GROUP
    kept = codes[:k]  # the other pairs' settings (codes under A-B force 0)
    at = np.clip(np.searchsorted(kept, rest), 0, k - 1)
    return ab * k + np.where(kept[at] == rest, at, rest % k)


def force_matrix(lf) -> np.ndarray:
    """The symmetric force matrix [..., 4, 4] of the authors' lf1..lf6 values [..., 6]."""
    lf = np.asarray(lf, np.float32)
    if lf.shape[-1:] != (6,):
        raise ValueError(f"lf must end in the 6 pair forces, got shape {lf.shape}")
    out = np.zeros(lf.shape[:-1] + (N_PUCKS, N_PUCKS), np.float32)
    for k, (i, j) in enumerate(LF_PAIRS):
        out[..., i, j] = lf[..., k]
        out[..., j, i] = lf[..., k]
    return out


def mass_index(masses) -> np.ndarray:
    """Index into ``MASS_VECTORS`` of mass vectors [..., 4]; ValueError if one is not there."""
    masses = np.asarray(masses, np.float32)
    table = np.array(MASS_VECTORS, np.float32)
    hit = np.all(masses[..., None, :] == table, axis=-1)  # [..., 3]
    if not np.all(hit.any(-1)):
        raise ValueError("masses must be one of (A, B) = (2, 1), (1, 1), (1, 2) with "
                         "distractors 1")
    return np.argmax(hit, -1)


def ab_force_index(force_index):
    """The A-B force answer (index into ``FORCE_ANSWERS``) of force indices (codes) [...]."""
    return force_index // _AB_GROUP


def question_marginals(log_posterior):
    """(log P(heavier) [..., 3] in MASS_ANSWERS order, log P(A-B force) [..., 3] in
    FORCE_ANSWERS order) of a normalised log posterior [..., 2187] over :func:`space`.

    These are the observer's mass and force marginals on this space (its ``force_classes``
    is 3). Works on numpy and jax arrays alike.
    """
    return marginals(jnp.asarray(log_posterior), len(MASS_VECTORS), N_FORCE_CODES,
                     len(FORCE_ANSWERS))


@dataclass(frozen=True, eq=False)
class Trials:
    """Exp 2's start states with their truths and who played them.

    conditions: ConditionSet of N (indices into :func:`space`); participant: str [N];
    world_id: int [N] (the authors' worlds 1-9).
    """

    conditions: ConditionSet
    participant: np.ndarray
    world_id: np.ndarray


def _read_csv(path):
    if not os.path.exists(path):
        raise FileNotFoundError(f"missing data file {path}: reinstall physim")
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def conditions(split: str = "test") -> Trials:
    """Exp 2's start states of ``split``: "train" (P01-P30, 270), "test" (P31-P40, 90) or
    "all" (360), in the table's order (participant, then world)."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}: expected one of {SPLITS}")
    rows = _read_csv(CONDITIONS_FILE)
    keep = {"train": TRAIN_PARTICIPANTS, "test": TEST_PARTICIPANTS}.get(split)
    rows = [r for r in rows if keep is None or r["participant"] in keep]
    num = lambda keys: np.array([[float(r[k]) for k in keys] for r in rows], np.float32)  # noqa: E731
    pos = num([f"{c}{k}" for k in range(1, 5) for c in ("x", "y")]).reshape(-1, N_PUCKS, 2)
    vel = num([f"{c}{k}" for k in range(1, 5) for c in ("vx", "vy")]).reshape(-1, N_PUCKS, 2)
    masses = num([f"m{k}" for k in range(1, 5)])
    forces = force_matrix(num([f"lf{k}" for k in range(1, 7)]))
    cs = make_condition_set(pos, vel, mass_index(masses), code_from_forces(forces), space())
    return Trials(conditions=cs, participant=np.array([r["participant"] for r in rows]),
                  world_id=np.array([int(r["world_id"]) for r in rows]))


def answers() -> list[dict]:
    """People's answers in Exp 2, one dict per trial (800): participant, order, practice,
    world_id, question ("mass" or "force"), answer (in the question's answer words),
    confidence (0-100), correct (0/1)."""
    out = []
    for r in _read_csv(ANSWERS_FILE):
        out.append(dict(participant=r["participant"], order=int(r["order"]),
                        practice=int(r["practice"]), world_id=int(r["world_id"]),
                        question=r["question"], answer=r["answer"],
                        confidence=float(r["confidence"]), correct=int(r["correct"])))
    return out


# --- the authors' per-frame recording format -------------------------------------------------

_HELD_NAMES = ("none", "object1", "object2", "object3", "object4")


def _truth_rows(truth_csv) -> dict:
    rows = _read_csv(truth_csv)
    need = {"file_index", "massA_object1", "massB_object2", "mass_object3", "mass_object4",
            "lf1", "lf2", "lf3", "lf4", "lf5", "lf6"}
    missing = sorted(need - set(rows[0] if rows else ()))
    if missing:
        raise ValueError(f"{truth_csv}: the truth table lacks the columns {missing}")
    return {int(r["file_index"]): r for r in rows}


def read_recordings(json_path, truth_csv) -> list:
    """The authors' per-frame recordings as :class:`physim.gamelog.GameLog` (docs/humans.md).

    json_path: a JSON list of trials, each a dict of column arrays (``frame``, ``time`` ms,
    ``idControlledObject`` none/object1..4, ``mouseX``/``mouseY`` px at 100 px per m,
    ``objectK.x/.y/.vx/.vy``). Their loop steps the world, records the row, then applies the
    held puck's impulse for the next step, so row t's mouse and held puck are the controls of
    the step from row t to row t + 1, which is GameLog's convention as it is.
    truth_csv: one row per trial with ``file_index`` (the position in the JSON list), the
    masses ``massA_object1``, ``massB_object2``, ``mass_object3``, ``mass_object4``, the pair
    forces ``lf1``..``lf6`` and, if present, the answers ``resp_mass`` (A, same, B) and
    ``resp_relationship`` (attract, none, repel) with their 0-100 confidences ``resp_massconf``
    and ``resp_relationshipconf``, kept in ``meta["answers"]`` and ``meta["confidence"]``.
    """
    import json

    from physim.gamelog import GameLog

    if not os.path.exists(json_path):
        raise FileNotFoundError(f"no such recording file: {json_path}")
    with open(json_path) as f:
        trials = json.load(f)
    if not isinstance(trials, list):
        raise ValueError(f"{json_path}: expected a JSON list of trials")
    truth = _truth_rows(truth_csv)
    logs = []
    for i, tr in enumerate(trials):
        if i not in truth:
            raise ValueError(f"{truth_csv}: no row with file_index {i}")
        r = truth[i]
        try:
            col = lambda k: np.asarray(tr[k], np.float64)  # noqa: E731
            pos = np.stack([np.stack([col(f"object{k}.x"), col(f"object{k}.y")], -1)
                            for k in range(1, 5)], 1)
            vel = np.stack([np.stack([col(f"object{k}.vx"), col(f"object{k}.vy")], -1)
                            for k in range(1, 5)], 1)
            ids = list(tr["idControlledObject"])
            cursor = np.stack([col("mouseX"), col("mouseY")], -1) / PIXELS_PER_METRE
            time_ms = col("time")
        except KeyError as e:
            raise ValueError(f"{json_path}: trial {i} lacks the column {e.args[0]!r}") from None
        bad = sorted(set(ids) - set(_HELD_NAMES))
        if bad:
            raise ValueError(f"{json_path}: trial {i}: unknown idControlledObject {bad[:3]}")
        held = np.array([_HELD_NAMES.index(x) for x in ids], np.int8)
        masses = np.array([float(r[k]) for k in ("massA_object1", "massB_object2",
                                                 "mass_object3", "mass_object4")], np.float32)
        forces = force_matrix([float(r[f"lf{k}"]) for k in range(1, 7)])
        meta = {k: r[k] for k in ("participant", "order", "worldId") if k in r}
        for q, col in (("mass", "resp_mass"), ("force", "resp_relationship")):
            if r.get(col):
                meta.setdefault("answers", {})[q] = r[col]
                meta.setdefault("confidence", {})[q] = float(r[col + "conf"])
        logs.append(GameLog(pos=pos, vel=vel, cursor=cursor, held=held, button=held > 0,
                            time_ms=time_ms - time_ms[0], masses=masses, forces=forces,
                            task="both", world=NAME, condition=-1,
                            player=str(r.get("participant", "")), meta=meta))
    return logs


def write_recordings(json_path, logs) -> None:
    """Write GameLogs in the authors' per-frame format (the inverse of :func:`read_recordings`
    up to float printing), atomically. For round-trip tests and for other tools that read it."""
    import json

    trials = []
    for g in logs:
        tr = {"frame": list(range(1, g.n_frames + 1)),
              "time": [float(x) for x in g.time_ms],
              "idControlledObject": [_HELD_NAMES[int(k)] for k in g.held],
              "mouseX": [float(x) for x in np.nan_to_num(g.cursor[:, 0]) * PIXELS_PER_METRE],
              "mouseY": [float(y) for y in np.nan_to_num(g.cursor[:, 1]) * PIXELS_PER_METRE]}
        for k in range(4):
            for c, a in (("x", g.pos[:, k, 0]), ("y", g.pos[:, k, 1]), ("vx", g.vel[:, k, 0]),
                         ("vy", g.vel[:, k, 1])):
                tr[f"object{k + 1}.{c}"] = [float(v) for v in a]
        trials.append(tr)
    tmp = os.fspath(json_path) + ".tmp"
    with open(tmp, "w") as f:
        json.dump(trials, f)
    os.replace(tmp, json_path)


def write_truths(csv_path, logs) -> None:
    """The truth table that :func:`read_recordings` reads, for ``logs`` (file_index = order)."""
    header = ["file_index", "massA_object1", "massB_object2", "mass_object3", "mass_object4"] + [
        f"lf{k}" for k in range(1, 7)]
    rows = [[i] + [float(m) for m in g.masses] + [float(g.forces[i_, j_]) for i_, j_ in LF_PAIRS]
            for i, g in enumerate(logs)]
    tmp = os.fspath(csv_path) + ".tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)
    os.replace(tmp, csv_path)


# --- environments --------------------------------------------------------------------------

N_ACTIONS = (N_FRAMES - 40) // 40
"""Discrete actions of 40 frames that fill a trial after the 40-frame passive window (44)."""
N_WINDOWS = (N_FRAMES - 40) // 10
"""Mouse windows of 10 frames that fill a trial after the passive window (176)."""


def make_env(target: str, split: str = "test", kind: str = "discrete",
             observation: str = "frames"):
    """The task as a physim environment: ``physim.env.PhysimEnv`` (kind "discrete") or
    ``physim.mouse.MouseEnv`` (kind "mouse") in :data:`WORLD`, on :func:`space` and the
    split's start states. target "mass" asks which puck is heavier, "force" how A and B
    relate (the force marginal is over the three A-B answers). The environments' own episode
    budget (24 actions, 96 windows) sets ``done``; a 30-s trial is :data:`N_ACTIONS` actions or
    :data:`N_WINDOWS` windows, which ``experiments.human_benchmark`` plays past ``done``."""
    from physim.env import PhysimEnv
    from physim.mouse import MouseEnv

    kinds = {"discrete": PhysimEnv, "mouse": MouseEnv}
    if kind not in kinds:
        raise ValueError(f"unknown kind {kind!r}: expected one of {sorted(kinds)}")
    return kinds[kind](target, cfg_world=WORLD, space=space(),
                       conditions=conditions(split).conditions, observation=observation)
