"""Render one game as a video: the arena, the pucks and forces, the cursor, and the posterior.

    python -m experiments.render --run DIR --condition K --out FILE.mp4
    python -m experiments.render --model {random,eig} --task {mass,force} --condition K \\
        --out FILE.gif [--hypotheses small:MxF] [--frames T]
    python -m experiments.render --model {random_mouse,scripted_mouse} --task {mass,force} \\
        --condition K --out FILE.gif [--hypotheses small:MxF] [--aim {far,uncertain}]
    common options: [--split {train,test}] [--seed S] [--fps 15] [--dpi 80] [--every 4]

``--run`` plays the greedy policy of the trained run in DIR (its latest checkpoint, as
``experiments.evaluate`` does; a curiosity run's with its predictor watching, on the run's
task); ``--model`` plays uniformly random actions or the greedy EIG
planner (``agents.planning.planner``, default settings) on the ``paper`` environment of ``--task``.
One game is played on condition K of the split (default test): the passive window, then up
to 24 actions until the episode is done.

Each drawn frame shows, left, the 6 x 4 m arena with the four pucks at their true positions
(numbered; the true mass in kg beside each), the true force links (blue solid: attraction,
red dashed: repulsion, width by magnitude), a short trail per puck, the cursor with its path
in this action (grey: earlier actions), the controlled puck ringed and tied to the cursor;
right, the mass and force marginals of the observer's posterior as bars (the true hypothesis
orange) with their entropies. The belief shown during an action is the one before it; it
updates on the action's last frame. The title names the task, the action and the target bits
found so far. Every ``--every``-th physics frame is drawn (60 / 4 = 15 frames per second of
simulated time, so the default ``--fps 15`` is real time) and the last frame is held 1 s.

The file type comes from the extension: ``.mp4`` (H.264 through imageio-ffmpeg) or ``.gif``
(Pillow, one palette for all frames). The file is written atomically (a temp file in the same
directory, then renamed). Measured sizes (reference space, random actions, test condition 0,
default settings, 640 x 288 pixels): mass, 4 actions: .gif 216 kB, .mp4 62 kB; force, 11
actions: .gif 537 kB, .mp4 133 kB, .gif at ``--dpi 60`` (480 x 216) 382 kB. A gif costs about
3.7 kB per drawn frame at dpi 80 and 2.6 kB at dpi 60, so a full 24-action game (265 frames)
is about 1 MB as a gif at the default dpi, 0.7 MB at ``--dpi 60``, and 0.25 MB as an mp4.
Time: one compile of the game (about 50 s on the 2-core CPU at the reference space), then
about 0.1 s per action and 0.04-0.1 s per drawn frame. Prints a one-line JSON summary. Usage errors (no run in DIR, --run
with --model, a condition out of range, an unknown extension, ...) exit with code 2 and one
``error:`` line before anything is compiled.

The free-mouse task (docs/mouse.md): ``--run`` of an ``experiments.train_mouse`` run (brax's
deterministic policy), ``--model random_mouse`` (uniform actions in [-1, 1]^3) or
``--model scripted_mouse`` (:mod:`agents.mouse.scripted` at its defaults, ``--aim``) draws the
game the same way, one segment per 10-frame window (segment 0: the passive window's last 10
frames, the first observation), the held puck as the controlled one, and the window's
velocity and button in the title.

Functions: :func:`play_game`, :func:`play_mouse_game` (JAX; returns a :class:`Game` of numpy arrays),
:func:`frame_schedule` and :func:`draw_frame` (matplotlib only, no JAX), :func:`write_video`.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import os
import sys
import warnings
from pathlib import Path
from typing import Iterable, Optional

import numpy as np

EXTENSIONS = (".mp4", ".gif")
MODELS = ("random", "eig", "random_mouse", "scripted_mouse")
BASE_SIZE_IN = (8.0, 3.6)  # figure size in inches: 640 x 288 pixels at the default dpi 80
PUCK_COLOURS = ("#1f77b4", "#2ca02c", "#9467bd", "#8c564b")
ATTRACT, REPEL = "#1f5fbf", "#d62728"
TRUE_COLOUR, BAR_COLOUR, CURSOR_COLOUR = "#ff7f0e", "#7f7f7f", "#000000"
WALL_COLOUR, ARENA_COLOUR = "#505050", "#f4f4f0"
KEY_COLOURS = PUCK_COLOURS + (ATTRACT, REPEL, TRUE_COLOUR, BAR_COLOUR, CURSOR_COLOUR,
                             WALL_COLOUR, ARENA_COLOUR)
TRAIL_FRAMES = 12
LEFT_SHARE = 0.6  # of the frame width: the arena panel


# --- the game as numpy arrays -------------------------------------------------------------


@dataclasses.dataclass
class Game:
    """One played game, host-side. Segment 0 is the passive window, segment i the i-th action.

    pos: float [A + 1, T, 4, 2] puck positions per frame; cursor: float [A + 1, T, 2] (NaN in
    segment 0); obj: int [A + 1] the controlled puck (0 none); actions: int [A];
    mass_marginal [A + 1, M] / force_marginal [A + 1, F]: the posterior marginals after each
    segment (row 0 uniform); mass_entropy / force_entropy [A + 1] (bits); target_bits [A + 1]
    (cumulative reward after each segment); true_masses [4], true_forces [4, 4];
    true_mass_index / true_force_index: the truth in the space; space_masses [M, 4];
    width, height, radius, wall (half-thickness): the world's lengths in metres;
    segment: what a segment is called in the title ("action", or "window" in a mouse game);
    labels: the title's name of each segment 1..A (None: the discrete action's name).
    """

    task: str
    split: str
    condition: int
    policy: str
    pos: np.ndarray
    cursor: np.ndarray
    obj: np.ndarray
    actions: np.ndarray
    mass_marginal: np.ndarray
    force_marginal: np.ndarray
    mass_entropy: np.ndarray
    force_entropy: np.ndarray
    target_bits: np.ndarray
    true_masses: np.ndarray
    true_forces: np.ndarray
    true_mass_index: int
    true_force_index: int
    space_masses: np.ndarray
    initial_entropy: float
    done: bool
    width: float = 6.0
    height: float = 4.0
    radius: float = 0.25
    wall: float = 0.2
    segment: str = "action"
    labels: Optional[tuple] = None

    @property
    def interior(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the free interior (inside the walls)."""
        return (self.wall, self.width - self.wall, self.wall, self.height - self.wall)

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    @property
    def n_frames(self) -> int:
        """T, frames per segment."""
        return self.pos.shape[1]


def _belief_and_reset(env):
    """(belief, reset) for a game's frames: ``belief(state)`` -> the marginals, entropies and
    bits drawn (traceable); ``reset(condition)`` -> (state, belief), jitted. Shared by the
    discrete and the mouse programs (both environments keep the observer's state in
    ``state.info["belief"]``)."""
    import jax
    import jax.numpy as jnp

    from physim import observer as O

    m, f = env.space.n_masses, env.space.n_forces

    def belief(state):
        s = O.posterior_summary(state.info["belief"], m, f)
        return dict(mass=jnp.exp(s["log_mass_marginal"]), force=jnp.exp(s["log_force_marginal"]),
                    mass_h=s["mass_entropy"], force_h=s["force_entropy"],
                    bits=state.info["cum_reward"])

    @jax.jit
    def reset(condition):
        state = env.reset_to(condition)
        return state, belief(state)

    return belief, reset


@functools.lru_cache(maxsize=8)
def _programs(env, act):
    """(reset, step), jitted once per (environment, action function)."""
    import jax
    import jax.numpy as jnp

    from physim.actions import decode_action

    belief, reset = _belief_and_reset(env)

    @jax.jit
    def step(params, key, state):
        batched = jax.tree.map(lambda x: x[None], state)  # policies act on a batch of games
        a = act(params, key, batched)[0].astype(jnp.int32)
        obj, path = decode_action(a, state.pipeline_state.cursor, env.cfg_obs.n_frames)
        nxt = env.step(state, a)
        return nxt, a, obj, path, belief(nxt)

    return reset, step


def play_game(env, policy, condition: int, key, label: str = "", split: str = "") -> Game:
    """Play one game of ``condition`` with ``policy`` (an agents.evaluation.Policy), stepping
    a jitted ``env.step`` in a Python loop until done (at most 24 actions). ``label`` (the
    policy) and ``split`` are only for the title."""
    from physim.env import MAX_ACTIONS

    state, obs, cursor, obj, actions, beliefs = _play(_programs(env, policy.act), policy.params,
                                                      condition, key, MAX_ACTIONS)
    return _game(env, split, condition, label, state, obs, cursor, obj,
                 np.asarray(actions, np.int32), beliefs)


def _play(programs, params, condition: int, key, max_steps: int):
    """The Python loop of one game: ``programs`` = (reset, step) of :func:`_programs` or
    :func:`_mouse_programs`, stepped until done or ``max_steps``. Returns (the last state,
    and per segment, the passive window first: observations [T, 4, 4], cursor paths [T, 2]
    (NaN in segment 0), controlled or held puck (0 none); per step: actions (numpy); per
    segment: beliefs)."""
    import jax
    import jax.numpy as jnp

    reset, step = programs
    state, bel = reset(jnp.int32(condition))
    obs = [np.asarray(state.info["observation"])]
    cursor, obj, actions, beliefs = [np.full((obs[0].shape[0], 2), np.nan, np.float32)], [0], \
        [], [bel]
    for _ in range(max_steps):
        key, k = jax.random.split(key)
        state, a, o, path, bel = step(params, k, state)
        obs.append(np.asarray(state.info["observation"]))
        cursor.append(np.asarray(path))
        obj.append(int(o))
        actions.append(np.asarray(a))
        beliefs.append(bel)
        if float(state.done) > 0:
            break
    return state, obs, cursor, obj, actions, beliefs


def _game(env, split, condition, label, state, obs, cursor, obj, actions, beliefs,
          **extra) -> Game:
    """The :class:`Game` of a finished play loop: its per-segment lists stacked, the truth
    and the drawing's geometry read from ``env``."""
    import jax

    beliefs = jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *beliefs)
    conds = env.conditions
    return Game(
        task=env.target, split=split, condition=int(condition),
        policy=label, pos=np.stack(obs)[..., 2:4], cursor=np.stack(cursor),
        obj=np.asarray(obj, np.int32), actions=actions,
        mass_marginal=beliefs["mass"], force_marginal=beliefs["force"],
        mass_entropy=beliefs["mass_h"], force_entropy=beliefs["force_h"],
        target_bits=beliefs["bits"], true_masses=np.asarray(conds.masses[condition]),
        true_forces=np.asarray(conds.forces[condition]),
        true_mass_index=int(conds.mass_index[condition]),
        true_force_index=int(conds.force_index[condition]),
        space_masses=np.asarray(env.space.masses), initial_entropy=float(env.initial_entropy),
        done=bool(float(state.done) > 0), width=env.cfg_world.width,
        height=env.cfg_world.height, radius=env.cfg_world.radius,
        wall=env.cfg_world.wall_half_thickness, **extra)


@functools.lru_cache(maxsize=8)
def _mouse_programs(env, act):
    """(reset, step) of a mouse game, jitted once per (environment, action function)."""
    import jax
    import jax.numpy as jnp

    from physim.mouse import MAX_CURSOR_SPEED, clean_action, window_path

    belief, reset = _belief_and_reset(env)

    @jax.jit
    def step(params, key, state):
        a = clean_action(act(params, key, state.obs[None])[0])
        cursor = state.pipeline_state.episode.cursor
        path = window_path(cursor, a[:2] * jnp.float32(MAX_CURSOR_SPEED))
        nxt = env.step(state, a)
        return nxt, a, nxt.info["held"], path, belief(nxt)

    return reset, step


def play_mouse_game(env, policy, condition: int, key, label: str = "",
                    split: str = "") -> Game:
    """Play one mouse game of ``condition`` (a :class:`physim.mouse.MouseEnv`) with ``policy``
    (an :class:`agents.mouse.evaluation.MousePolicy`), one jitted window at a time until
    done (at most 96 windows); segments are windows."""
    from physim.mouse import MAX_WINDOWS

    state, obs, cursor, obj, actions, beliefs = _play(_mouse_programs(env, policy.act),
                                                      policy.params, condition, key,
                                                      MAX_WINDOWS)
    labels = tuple(f"velocity ({a[0]:+.2f}, {a[1]:+.2f}), button {a[2]:+.2f}, "
                   + (f"holding puck {held}" if held else "nothing held")
                   for a, held in zip(actions, obj[1:]))
    return _game(env, split, condition, label, state, obs, cursor, obj,
                 np.asarray(actions, np.float32).reshape(-1, 3), beliefs, segment="window",
                 labels=labels)


# --- drawing (matplotlib, no JAX) ----------------------------------------------------------


def frame_schedule(n_segments: int, n_frames: int, every: int) -> list[tuple[int, int]]:
    """(segment, frame) pairs to draw: every ``every``-th frame of each segment, always
    including its last frame (where the belief updates)."""
    times = list(range(every - 1, n_frames, every))
    if not times or times[-1] != n_frames - 1:
        times.append(n_frames - 1)
    return [(s, t) for s in range(n_segments) for t in times]


def frame_size(dpi: float) -> tuple[int, int]:
    """(height, width) in pixels of a drawn frame: even numbers (H.264 needs them)."""
    w, h = BASE_SIZE_IN
    return 2 * max(8, round(h * dpi / 2)), 2 * max(16, round(w * dpi / 2))


def _panel_widths(dpi: float) -> tuple[int, int]:
    """Pixel widths of the arena (left) and posterior (right) panels; they add up to the frame."""
    _, w = frame_size(dpi)
    left = 2 * round(LEFT_SHARE * w / 2)
    return left, w - left


class Drawer:
    """Two Agg figures (no pyplot): the arena with the title (redrawn every frame) and the
    posterior bars (drawn once per belief, cached); frames are the two side by side."""

    def __init__(self, dpi: float = 80):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.dpi = dpi
        self.height, self.width = frame_size(dpi)
        w_left, w_right = _panel_widths(dpi)
        self.arena_fig = Figure(figsize=(w_left / dpi, self.height / dpi), dpi=dpi)
        FigureCanvasAgg(self.arena_fig)
        self.arena_ax = self.arena_fig.add_axes((0.02, 0.07, 0.96, 0.79))
        self.bars_fig = Figure(figsize=(w_right / dpi, self.height / dpi), dpi=dpi)
        FigureCanvasAgg(self.bars_fig)
        grid = self.bars_fig.add_gridspec(2, 1, left=0.09, right=0.97, bottom=0.1, top=0.83,
                                          hspace=0.75)
        self.mass_ax = self.bars_fig.add_subplot(grid[0])
        self.force_ax = self.bars_fig.add_subplot(grid[1])
        self._bars_key, self._bars_img = None, None

    def bars(self, game: Game, b: int) -> np.ndarray:
        key = (id(game), b)
        if key != self._bars_key:
            self.mass_ax.cla()
            self.force_ax.cla()
            m_map = int(np.argmax(game.mass_marginal[b]))
            _draw_marginal(self.mass_ax, game.mass_marginal[b], float(game.mass_entropy[b]),
                           game.true_mass_index, "mass",
                           f"true [{_mass_text(game.true_masses)}], most probable "
                           f"[{_mass_text(game.space_masses[m_map])}]")
            f_map = int(np.argmax(game.force_marginal[b]))
            _draw_marginal(self.force_ax, game.force_marginal[b], float(game.force_entropy[b]),
                           game.true_force_index, "force",
                           f"hypothesis: true {game.true_force_index}, most probable {f_map}")
            self._bars_img = _canvas_rgb(self.bars_fig)
            self._bars_key = key
        return self._bars_img

    def arena(self, game: Game, s: int, t: int, b: int) -> np.ndarray:
        self.arena_ax.cla()
        for txt in list(self.arena_fig.texts):
            txt.remove()
        _draw_arena(self.arena_ax, game, s, t)
        self.arena_fig.text(0.03, 0.985, _title(game, s, b), ha="left", va="top", fontsize=7.5)
        self.arena_fig.text(0.03, 0.015, "links: blue = attract, red dashed = repel;  "
                            "x = cursor, ringed = controlled", ha="left", va="bottom",
                            fontsize=6, color="#404040")
        return _canvas_rgb(self.arena_fig)


def _canvas_rgb(fig) -> np.ndarray:
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3]


def _mass_text(masses) -> str:
    return " ".join(f"{m:g}" for m in np.asarray(masses))


def _draw_arena(ax, game: Game, s: int, t: int) -> None:
    from matplotlib.patches import Circle, Rectangle

    ax.set_xlim(0, game.width)
    ax.set_ylim(0, game.height)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.add_patch(Rectangle((0, 0), game.width, game.height, facecolor=WALL_COLOUR,
                           edgecolor="none"))
    x0, x1, y0, y1 = game.interior
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor=ARENA_COLOUR,
                           edgecolor="none"))
    pos = game.pos[s, t]
    forces = game.true_forces
    for i in range(4):
        for j in range(i + 1, 4):
            f = float(forces[i, j])
            if f == 0:
                continue
            ax.plot(*zip(pos[i], pos[j]), color=ATTRACT if f > 0 else REPEL,
                    linestyle="-" if f > 0 else "--", linewidth=0.7 * abs(f), alpha=0.6,
                    zorder=1)
    # trails: the last frames of this segment (and of the previous one)
    flat = game.pos[: s + 1].reshape(-1, 4, 2)
    now = s * game.n_frames + t
    trail = flat[max(0, now - TRAIL_FRAMES): now + 1]
    for k in range(4):
        ax.plot(trail[:, k, 0], trail[:, k, 1], color=PUCK_COLOURS[k], linewidth=1.0,
                alpha=0.5, zorder=2)
    # the cursor: earlier actions grey, this one's path so far black
    if s > 0:
        past = game.cursor[1:s].reshape(-1, 2)
        if len(past):
            ax.plot(past[:, 0], past[:, 1], color="#b0b0b0", linewidth=0.6, zorder=2)
        path = game.cursor[s, : t + 1]
        ax.plot(path[:, 0], path[:, 1], color=CURSOR_COLOUR, linewidth=1.0, zorder=4)
        c = game.cursor[s, t]
        obj = int(game.obj[s])
        if obj > 0:
            ax.plot(*zip(c, pos[obj - 1]), color=CURSOR_COLOUR, linestyle=":", linewidth=1.0,
                    zorder=4)
        ax.plot([c[0]], [c[1]], marker="x", color=CURSOR_COLOUR, markersize=7,
                markeredgewidth=1.8, zorder=6)
    for k in range(4):
        controlled = s > 0 and int(game.obj[s]) == k + 1
        ax.add_patch(Circle(pos[k], game.radius, facecolor=PUCK_COLOURS[k], alpha=0.9,
                            edgecolor="black" if controlled else "white",
                            linewidth=2.5 if controlled else 0.8, zorder=5))
        ax.text(pos[k, 0], pos[k, 1], str(k + 1), ha="center", va="center", color="white",
                fontsize=8, fontweight="bold", zorder=7)
        ax.text(pos[k, 0], pos[k, 1] + 1.45 * game.radius, f"{game.true_masses[k]:g} kg",
                ha="center", va="bottom", fontsize=6.5, zorder=7)


def _draw_marginal(ax, probs, entropy: float, true_index: int, what: str, note: str) -> None:
    from matplotlib.ticker import MaxNLocator

    n = len(probs)
    ax.axvspan(true_index - 0.5, true_index + 0.5, color=TRUE_COLOUR, alpha=0.25, lw=0)
    colours = [TRUE_COLOUR if i == true_index else BAR_COLOUR for i in range(n)]
    ax.bar(np.arange(n), probs, width=0.85, color=colours)
    ax.set_xlim(-0.7, n - 0.3)
    ax.set_ylim(0, 1)
    ax.set_yticks([0, 0.5, 1])
    ax.xaxis.set_major_locator(MaxNLocator(nbins=8, integer=True))
    ax.tick_params(labelsize=6, length=2, pad=1)
    ax.set_title(f"{what} marginal: H = {entropy:.2f} bits", fontsize=7.5, pad=3)
    ax.set_xlabel(note, fontsize=6.5, labelpad=1)


def _title(game: Game, s: int, b: int) -> str:
    from physim.actions import action_name

    head = f"{game.task} task, {game.split} condition {game.condition}"
    if game.policy:
        head += f", {game.policy}"
    if s == 0:
        what = "passive window (no action yet)"
    elif game.labels is not None:
        what = f"{game.segment} {s}/{game.n_actions}: {game.labels[s - 1]}"
    else:
        what = f"action {s}/{game.n_actions}: {action_name(int(game.actions[s - 1]))}"
    bits = (f"{game.target_bits[b]:.2f} of {game.initial_entropy:.2f} {game.task} bits found "
            f"(done at 95%)")
    if b == game.n_actions and game.done:
        bits += ": done"
    return f"{head}\n{what}\n{bits}"


def draw_frame(game: Game, s: int, t: int, drawer: Optional[Drawer] = None,
               dpi: float = 80) -> np.ndarray:
    """Frame t of segment s as uint8 RGB [H, W, 3] (H, W = :func:`frame_size` of the
    drawer's dpi). Reuse one :class:`Drawer` across frames: it caches the posterior panel.
    The belief shown is the one after segment s on its last frame, before it otherwise."""
    drawer = Drawer(dpi) if drawer is None else drawer
    b = s if t == game.n_frames - 1 else max(s - 1, 0)
    left, right = drawer.arena(game, s, t, b), drawer.bars(game, b)
    w_left, w_right = _panel_widths(drawer.dpi)
    h = drawer.height
    return np.concatenate([_fit(left, h, w_left), _fit(right, h, w_right)], axis=1)


def _fit(img: np.ndarray, h: int, w: int) -> np.ndarray:
    """Crop / pad (white) to exactly h x w (guards against a pixel of rounding)."""
    img = img[:h, :w]
    out = np.full((h, w, 3), 255, np.uint8)
    out[: img.shape[0], : img.shape[1]] = img
    return out


def render_frames(game: Game, every: int = 4, dpi: float = 80, hold: int = 0):
    """Yield the game's frames (uint8 RGB), then the last one ``hold`` more times."""
    drawer = Drawer(dpi)
    img = None
    for s, t in frame_schedule(game.n_actions + 1, game.n_frames, every):
        img = draw_frame(game, s, t, drawer)
        yield img
    for _ in range(hold):
        yield img


# --- writing --------------------------------------------------------------------------------


def write_video(path: Path, frames: Iterable[np.ndarray], fps: float) -> int:
    """Write the frames to ``path`` (.mp4 or .gif, by extension) atomically; the frame count."""
    from experiments.runs import atomic_write

    path = Path(path)
    ext = path.suffix.lower()
    if ext not in EXTENSIONS:
        raise ValueError(f"unknown extension {path.suffix!r}: expected one of {EXTENSIONS}")
    count = [0]

    def write_mp4(tmp):
        import imageio_ffmpeg

        writer = None
        for img in frames:
            if writer is None:  # the temp name does not end in .mp4: name the container
                writer = imageio_ffmpeg.write_frames(
                    tmp, (img.shape[1], img.shape[0]), fps=fps, codec="libx264", quality=5,
                    macro_block_size=2, output_params=["-f", "mp4"], ffmpeg_log_level="error")
                with warnings.catch_warnings():  # fork + exec of ffmpeg: JAX's warning is moot
                    warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
                    writer.send(None)
            writer.send(np.ascontiguousarray(img))
            count[0] += 1
        if writer is not None:
            writer.close()

    def write_gif(tmp):
        from PIL import Image

        images, palette = [], None
        for img in frames:
            im = Image.fromarray(img)
            if palette is None:  # one palette for all frames: the first one and the key colours
                palette = Image.fromarray(_with_swatch(img)).quantize(
                    colors=64, method=Image.Quantize.MEDIANCUT)
            images.append(im.quantize(palette=palette, dither=Image.Dither.NONE))
        count[0] = len(images)
        if images:
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                           duration=round(1000 / fps), loop=0, optimize=False)

    def write(tmp):
        (write_mp4 if ext == ".mp4" else write_gif)(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp made it 0600; a video is for sharing

    atomic_write(path, write)
    return count[0]


def _with_swatch(img: np.ndarray) -> np.ndarray:
    """``img`` above a strip of solid blocks of the key colours, so that a palette made from it
    holds them even where the first frame shows them only as slivers (the true bar of a
    uniform prior, an uncontrolled first frame)."""
    h, w, _ = img.shape
    rows = np.full((max(8, h // 4), w, 3), 255, np.uint8)
    edges = np.linspace(0, w, len(KEY_COLOURS) + 1).astype(int)
    for c, a, b in zip(KEY_COLOURS, edges[:-1], edges[1:]):
        rows[:, a:b] = [int(c[i:i + 2], 16) for i in (1, 3, 5)]
    return np.concatenate([img, rows], axis=0)


def _umask() -> int:
    mask = os.umask(0o22)
    os.umask(mask)
    return mask


# --- command line -----------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    from physim.conditions import SPLITS
    from physim.observer import TARGETS

    ap = argparse.ArgumentParser(prog="python -m experiments.render",
                                 description="Render one game of a policy as .mp4 or .gif.")
    ap.add_argument("--run", type=Path, help="a training run directory (its greedy policy)")
    ap.add_argument("--model", choices=MODELS, help="a policy without a run")
    ap.add_argument("--task", choices=TARGETS, help="with --model")
    ap.add_argument("--aim", choices=("far", "uncertain"), default="far",
                    help="with --model scripted_mouse (agents.mouse.scripted.AIMS)")
    ap.add_argument("--hypotheses", default=None, help="with --model: 'reference' (default) "
                    "or 'small:MxF'")
    ap.add_argument("--frames", type=int, default=None, help="with --model: frames per action "
                    "(40)")
    ap.add_argument("--condition", type=int, required=True, help="condition index in the split")
    ap.add_argument("--split", choices=SPLITS, default="test")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True, help="FILE.mp4 or FILE.gif")
    ap.add_argument("--fps", type=float, default=15.0)
    ap.add_argument("--dpi", type=float, default=80.0)
    ap.add_argument("--every", type=int, default=4, help="draw every N-th physics frame")
    return ap


def _check_output(ap, args) -> None:
    """``--out`` (a known extension, in a writable directory) and the drawing options
    (``--fps``, ``--dpi``, ``--every``): usage errors, exit 2."""
    from experiments.runs import check_writable

    if args.out.suffix.lower() not in EXTENSIONS:
        ap.error(f"--out: unknown extension {args.out.suffix!r} (expected .mp4 or .gif)")
    check_writable(ap, args.out.parent)
    if args.fps <= 0 or args.dpi <= 0 or args.every < 1:
        ap.error("--fps and --dpi must be > 0 and --every >= 1")


def _config(ap, args):
    """The TrainConfig (and run dir or None) from the arguments; usage errors exit 2."""
    from agents.dqn.config import TrainConfig, make_config

    if (args.run is None) == (args.model is None):
        ap.error("give exactly one of --run DIR or --model {random,eig}")
    _check_output(ap, args)
    if args.run is not None:
        for name in ("task", "hypotheses", "frames"):
            if getattr(args, name) is not None:
                ap.error(f"--{name} goes with --model (a run has its own)")
        if not (args.run / "config.json").exists():
            ap.error(f"--run: no run in {args.run} (config.json missing)")
        try:
            return TrainConfig.from_json((args.run / "config.json").read_text())
        except ValueError as e:
            ap.error(f"--run: {e}")
    if args.task is None:
        ap.error(f"--model {args.model} needs --task")
    try:
        return make_config("paper", task=args.task, seed=args.seed,
                           hypotheses=args.hypotheses or "reference",
                           n_frames=40 if args.frames is None else args.frames)
    except ValueError as e:
        ap.error(str(e))


def _check_condition(ap, args) -> None:
    """``--condition`` within the split (usage error, exit 2), checked before any environment
    is built: every space and both tasks play the reference split's 60 / 20 conditions."""
    from physim.conditions import get_split

    n = len(get_split(args.split))
    if not 0 <= args.condition < n:
        ap.error(f"--condition {args.condition} out of range 0..{n - 1} for the "
                 f"{args.split} split")


def _mouse_game(ap, args) -> Game:
    """The mouse game of ``--run`` (a mouse run) or ``--model random_mouse`` /
    ``scripted_mouse``; usage errors
    exit 2 before anything is compiled."""
    from agents.mouse import evaluation as mouse_evaluation, ppo as mouse_ppo

    _check_output(ap, args)
    if args.frames is not None:
        ap.error("--frames: a mouse game's windows are 10 frames")
    if args.run is not None:
        if args.task is not None or args.hypotheses is not None:
            ap.error("--task / --hypotheses go with --model (a run has its own)")
        try:
            cfg, brax_policy = mouse_ppo.load_policy(args.run)
        except (FileNotFoundError, ValueError) as e:
            ap.error(f"--run: {e}")
        policy, label = mouse_evaluation.brax_policy(brax_policy), "mouse PPO (deterministic)"
    else:
        if args.task is None:
            ap.error(f"--model {args.model} needs --task")
        try:
            space = args.hypotheses or "reference"
            cfg = mouse_ppo.MousePPOConfig(task=args.task, seed=args.seed, hypotheses=space,
                                           eval_hypotheses=space)
        except ValueError as e:
            ap.error(str(e))
        if args.model == "scripted_mouse":
            from agents.mouse.scripted import scripted_mouse_policy

            policy = scripted_mouse_policy(aim=args.aim, task=args.task)
            label = f"scripted mouse (aim {args.aim})"
        else:
            policy, label = mouse_evaluation.random_mouse_policy(), "random mouse actions"
    _check_condition(ap, args)
    env = mouse_ppo.make_eval_env(cfg, args.split)
    import jax

    return play_mouse_game(env, policy, args.condition, jax.random.PRNGKey(args.seed), label,
                           args.split)


def main(argv: Optional[list] = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    from agents.mouse.ppo import is_mouse_run

    mouse_model = args.model in ("random_mouse", "scripted_mouse")
    if mouse_model or (args.run is not None and args.model is None and is_mouse_run(args.run)):
        game = _mouse_game(ap, args)
        return _write(args, game)
    from agents.curiosity.config import is_curiosity_run

    if args.run is not None and args.model is None and is_curiosity_run(args.run):
        return _write(args, _curiosity_game(ap, args))
    cfg = _config(ap, args)

    from agents.dqn.config import make_env

    _check_condition(ap, args)  # usage errors before the env is built (seconds)
    if args.run is not None:
        from experiments.evaluate import load_policy

        try:
            cfg, policy = load_policy(args.run)
        except (FileNotFoundError, ValueError) as e:
            ap.error(f"--run: {e}")
        label = f"{cfg.model} (greedy)"
    env = make_env(cfg, args.split)
    if args.model == "eig":
        from agents.planning.planner import eig_policy

        policy, label = eig_policy(env), "EIG planner"
    elif args.model is not None:
        from agents.evaluation import random_policy

        policy, label = random_policy(), "random actions"

    import jax

    game = play_game(env, policy, args.condition, jax.random.PRNGKey(args.seed), label,
                     args.split)
    return _write(args, game)


def _replay_act(actions, key, state):
    """A policy that plays the recorded ``actions`` int32 [24] in order (one game)."""
    return actions[state.pipeline_state.n_actions]


def _curiosity_game(ap, args) -> Game:
    """A curiosity run's greedy game: played with its predictor watching
    (``agents.curiosity.play``, as ``evaluate`` plays it), then replayed action by action
    for the drawing (the environment is deterministic: the same game)."""
    import jax
    import jax.numpy as jnp

    from agents.curiosity import config as cc, play as cp
    from agents.evaluation import Policy
    from experiments.evaluate import load_curiosity

    _check_output(ap, args)
    for name in ("task", "hypotheses", "frames"):
        if getattr(args, name) is not None:
            ap.error(f"--{name} goes with --model (a run has its own)")
    _check_condition(ap, args)
    try:
        cfg, q_ts, pred = load_curiosity(args.run)
    except (FileNotFoundError, ValueError) as e:
        ap.error(f"--run: {e}")
    env = cc.make_env(cfg, args.split)
    key = jax.random.PRNGKey(args.seed)
    games = cp.play(cfg, env, q_ts, pred, key, np.asarray([args.condition]))
    policy = Policy(_replay_act, jnp.asarray(games["actions"][0], jnp.int32))
    return play_game(env, policy, args.condition, key, f"curiosity, {cfg.reward} (greedy)",
                     args.split)


def _write(args, game: Game) -> int:
    """Draw ``game`` into ``args.out`` and print the summary line."""
    frames = render_frames(game, args.every, args.dpi, hold=max(1, round(args.fps)))
    n = write_video(args.out, frames, args.fps)
    print(json.dumps(dict(out=str(args.out), bytes=os.path.getsize(args.out), frames=n,
                          task=game.task, split=args.split, condition=args.condition,
                          policy=game.policy, actions=game.n_actions,
                          target_bits=round(float(game.target_bits[-1]), 4), done=game.done)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
