"""A short demo rollout: test condition 0, one random action, under the true hypothesis.

    python -m experiments.demo [--seed S] [--out DIR]

Prints the action, where each puck went and how fast, and writes DIR/demo.png (the puck
paths in the arena) and DIR/demo.json (the numbers), atomically.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import physim
from physim import actions
from physim.conditions import draw_reference
from experiments.runs import atomic_write as _atomic_write, check_writable


def main(argv=None):
    ap = argparse.ArgumentParser(description="physim demo rollout")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("runs/demo"))
    ap.add_argument("--actions", type=int, default=6, help="how many random actions to chain")
    args = ap.parse_args(argv)
    check_writable(ap, args.out)
    if args.actions < 1:
        ap.error("--actions must be >= 1")

    cfg = physim.WorldConfig()
    space, _, test = draw_reference()
    c = test.condition(0)
    masses = space.masses[c.mass_index]
    forces = space.forces[c.force_index]
    rng = np.random.default_rng(args.seed)
    state = physim.PuckState(pos=jnp.asarray(c.pos, jnp.float32),
                             vel=jnp.asarray(c.vel, jnp.float32))
    cursor = jnp.zeros(2, jnp.float32)
    paths, cursors, names = [], [], []
    for _ in range(args.actions):
        a = int(rng.integers(actions.N_ACTIONS))
        obj, path = actions.decode_action(a, cursor)
        traj = physim.rollout(cfg, state, masses, forces, int(obj), path)
        state = physim.PuckState(pos=traj.pos[-1], vel=traj.vel[-1])
        cursor = path[-1]
        paths.append(np.asarray(traj.pos))
        cursors.append(np.asarray(path))
        names.append(actions.action_name(a))
    pos = np.concatenate(paths)
    speed = np.linalg.norm(np.asarray(state.vel), axis=-1)
    print(f"test condition 0: masses {masses.tolist()}, {len(names)} actions "
          f"({len(pos)} frames, backend {jax.default_backend()})")
    for i, n in enumerate(names):
        print(f"  action {i + 1}: {n}")
    for k in range(4):
        travel = np.linalg.norm(np.diff(pos[:, k], axis=0), axis=-1).sum()
        print(f"  puck {k + 1}: ({c.pos[k][0]:.2f}, {c.pos[k][1]:.2f}) -> "
              f"({pos[-1, k, 0]:.2f}, {pos[-1, k, 1]:.2f}), travelled {travel:.2f} m, "
              f"final speed {speed[k]:.2f} m/s")

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.3))
    x0, x1, y0, y1 = cfg.interior
    ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=2))
    for k in range(4):
        ax.plot(pos[:, k, 0], pos[:, k, 1], lw=1.2, label=f"puck {k + 1} ({masses[k]:.0f} kg)")
        ax.add_patch(plt.Circle(pos[-1, k], cfg.radius, alpha=0.3, color=f"C{k}"))
    cur = np.concatenate(cursors)
    ax.plot(cur[:, 0], cur[:, 1], "k:", lw=1, label="cursor")
    ax.set_aspect("equal")
    ax.set_xlim(0, cfg.width)
    ax.set_ylim(0, cfg.height)
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("physim demo: test condition 0, random actions")
    _atomic_write(args.out / "demo.png", lambda p: fig.savefig(p, dpi=80, format="png"))
    summary = {"actions": names, "final_pos": pos[-1].tolist(), "final_speed": speed.tolist()}
    _atomic_write(args.out / "demo.json",
                  lambda p: Path(p).write_text(json.dumps(summary, indent=1)))
    print(f"wrote {args.out / 'demo.png'} and {args.out / 'demo.json'}")


if __name__ == "__main__":
    main()
