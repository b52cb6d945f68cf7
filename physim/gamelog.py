"""One frame-log type for every player: agents, scripted controllers, people in the browser, and
imported recordings.

A :class:`GameLog` is one game, frame by frame, in physim's units (metres, seconds, kilograms
in the world's mass convention). Frame 0 is the game's start state. The control columns say
what was applied in the step from frame t to frame t + 1, as in ``physim.physics.step``:

    state[t + 1] = step(state[t], masses, forces, held[t], cursor[t])

so ``held[-1]`` and ``cursor[-1]`` belong to a step that the log does not hold.

Fields (host-side numpy; T frames):
  pos, vel:  float32 [T, 4, 2]: the pucks' positions (m) and velocities (m/s).
  cursor:    float32 [T, 2]: the cursor (m); NaN where no cursor was recorded.
  held:      int8 [T]: the puck controlled in the next step, 0 none or k = 1..4 (physim's
             ``obj`` convention).
  button:    bool [T]: the mouse button (or an agent's grab) held down.
  time_ms:   float64 [T]: wall-clock milliseconds since frame 0 (frame * 1000 / 60 for a
             simulated game).
  masses:    float32 [4]: the true masses; forces: float32 [4, 4], the true force matrix.
  task:      "mass" or "force" (the question the player was asked; "both" where both were).
  world:     the world preset's name ("paper", "bramley2018").
  condition: the condition's id (an index into the task's condition set, or -1).
  player:    who played ("random", "planner", "P03", a participant token, ...).
  meta:      free-form JSON-able dict (browser, seed, ...). The scorer
             (``experiments.score_humans``) reads two keys where present:
             ``answers`` {question: answer} and ``confidence`` {question: 0-100}, with
             questions "mass" and "force". Answers are the question's own words in the
             bramley2018 world (``physim.bramley.MASS_ANSWERS`` / ``FORCE_ANSWERS``) and, in
             the paper's world, the mass vector [4] / the six pair forces in
             ``physim.bramley.LF_PAIRS`` order.

Many games are stored in one columnar ``.npz`` (:func:`save_logs`, :func:`load_logs`): the
frame columns concatenated over games, ``offsets`` [G + 1] marking each game's rows, and the
per-game fields as arrays of length G. Written atomically.
"""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Sequence

import numpy as np

from physim.atomic_files import atomic_write

N_PUCKS = 4
TASKS = ("mass", "force", "both")
_FRAME_FIELDS = ("pos", "vel", "cursor", "held", "button", "time_ms")
_FRAME_DTYPES = {"pos": np.float32, "vel": np.float32, "cursor": np.float32, "held": np.int8,
                 "button": np.bool_, "time_ms": np.float64}
_FRAME_TRAILING = {"pos": (N_PUCKS, 2), "vel": (N_PUCKS, 2), "cursor": (2,), "held": (),
                   "button": (), "time_ms": ()}


@dataclasses.dataclass(frozen=True, eq=False)
class GameLog:
    """One game's frames and its truth (see the module docstring for the fields)."""

    pos: np.ndarray
    vel: np.ndarray
    cursor: np.ndarray
    held: np.ndarray
    button: np.ndarray
    time_ms: np.ndarray
    masses: np.ndarray
    forces: np.ndarray
    task: str = "mass"
    world: str = "paper"
    condition: int = -1
    player: str = ""
    meta: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        t = np.shape(self.pos)[0] if np.ndim(self.pos) else -1
        if t < 1:
            raise ValueError(f"GameLog: pos must have shape [T, 4, 2] with T >= 1, got {np.shape(self.pos)}")
        for name in _FRAME_FIELDS:
            a = np.asarray(getattr(self, name), dtype=_FRAME_DTYPES[name])
            want = (t,) + _FRAME_TRAILING[name]
            if a.shape != want:
                raise ValueError(f"GameLog: {name} must have shape {list(want)}, got {list(a.shape)}")
            object.__setattr__(self, name, a)
        for name in ("pos", "vel"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"GameLog: {name} holds NaN or infinite values")
        if self.held.min() < 0 or self.held.max() > N_PUCKS:
            raise ValueError(f"GameLog: held must lie in 0..{N_PUCKS} (0 = none), "
                             f"got {self.held.min()}..{self.held.max()}")
        masses = np.asarray(self.masses, np.float32)
        forces = np.asarray(self.forces, np.float32)
        if masses.shape != (N_PUCKS,) or forces.shape != (N_PUCKS, N_PUCKS):
            raise ValueError(f"GameLog: masses must be [4] and forces [4, 4], got "
                             f"{list(masses.shape)} and {list(forces.shape)}")
        object.__setattr__(self, "masses", masses)
        object.__setattr__(self, "forces", forces)
        if self.task not in TASKS:
            raise ValueError(f"GameLog: task must be one of {TASKS}, got {self.task!r}")
        object.__setattr__(self, "condition", int(self.condition))

    @property
    def n_frames(self) -> int:
        """T."""
        return self.pos.shape[0]

    def frames(self, start: int, stop: int) -> "GameLog":
        """The frames start..stop-1 as a log of their own (time_ms not rebased)."""
        if not 0 <= start < stop <= self.n_frames:
            raise ValueError(f"GameLog.frames: need 0 <= start < stop <= {self.n_frames}, got {start}, {stop}")
        return dataclasses.replace(self, **{f: getattr(self, f)[start:stop] for f in _FRAME_FIELDS})


def simulated_log(pos, vel, cursor, held, masses, forces, *, dt: float = 1.0 / 60.0,
                  button=None, **fields) -> GameLog:
    """A log of a simulated game: time_ms = frame * dt * 1000, button = (held > 0) unless given."""
    held = np.asarray(held)
    t = held.shape[0]
    return GameLog(pos=pos, vel=vel, cursor=cursor, held=held,
                   button=(held > 0) if button is None else button,
                   time_ms=np.arange(t) * (dt * 1000.0), masses=masses, forces=forces, **fields)


def save_logs(path, logs: Sequence[GameLog]) -> None:
    """Write games to one columnar .npz, atomically (a temporary file, then a rename)."""
    logs = list(logs)
    if not logs:
        raise ValueError("save_logs: no games to write")
    lengths = np.array([g.n_frames for g in logs], np.int64)
    arrays = {f: np.concatenate([getattr(g, f) for g in logs]) for f in _FRAME_FIELDS}
    arrays["offsets"] = np.concatenate([[0], np.cumsum(lengths)])
    arrays["masses"] = np.stack([g.masses for g in logs])
    arrays["forces"] = np.stack([g.forces for g in logs])
    arrays["condition"] = np.array([g.condition for g in logs], np.int64)
    for name in ("task", "world", "player"):
        arrays[name] = np.array([getattr(g, name) for g in logs], dtype=str)
    arrays["meta"] = np.array([json.dumps(g.meta, sort_keys=True) for g in logs], dtype=str)
    def write(tmp):
        with open(tmp, "wb") as f:  # a file object: np.savez would add ".npz" to a name
            np.savez_compressed(f, **arrays)
    atomic_write(path, write)


def load_logs(path) -> list[GameLog]:
    """The games of a file written by :func:`save_logs`, in order."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"load_logs: no such file: {path}")
    with np.load(path, allow_pickle=False) as z:
        missing = [k for k in _FRAME_FIELDS + ("offsets", "masses", "forces") if k not in z.files]
        if missing:
            raise ValueError(f"load_logs: {path} is not a game-log file (missing {missing})")
        d = {k: z[k] for k in z.files}
    off = d["offsets"]
    out = []
    for g in range(len(off) - 1):
        a, b = int(off[g]), int(off[g + 1])
        out.append(GameLog(**{f: d[f][a:b] for f in _FRAME_FIELDS}, masses=d["masses"][g],
                           forces=d["forces"][g], task=str(d["task"][g]), world=str(d["world"][g]),
                           condition=int(d["condition"][g]), player=str(d["player"][g]),
                           meta=json.loads(str(d["meta"][g]))))
    return out
