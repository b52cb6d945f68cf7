"""Which browser engine reproduces physim: ``python -m experiments.lab.engines [--n 300]``.

Runs physim's random scenes (``physim.scenes.random_scenes``: forces, control, wall bounces,
puck collisions, overlapping starts; 40 frames each) in node through lab/src/physics.js
(physim's stepper written out in JavaScript), planck.js (a JavaScript Box2D port) and
box2d-wasm (Box2D 2.4.1 compiled to WebAssembly), and prints, per engine, how far each scene's pucks get from ``physim.rollout``'s after 10 and
40 frames: the share within 1 cm, the median, p99 and max of the per-scene largest distance.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
from pathlib import Path

import numpy as np

import physim
from physim.scenes import random_scenes

WEB = Path(__file__).resolve().parents[2] / "lab"
ENGINES = {"physics.js": WEB / "src" / "rollout_cli.js",
           "planck": WEB / "src" / "planck_rollout_cli.js",
           "box2d-wasm": WEB / "src" / "box2d_wasm_rollout_cli.js"}


def node_rollout(script: Path, cfg: physim.WorldConfig, scenes: list[dict]) -> np.ndarray:
    """pos [N, T, 4, 2] after each step, from a node rollout script (lab/src/*_cli.js)."""
    payload = json.dumps(dict(cfg=dataclasses.asdict(cfg), scenes=scenes))
    p = subprocess.run(["node", str(script)], input=payload, capture_output=True, text=True,
                       cwd=WEB)
    if p.returncode:
        raise RuntimeError(f"{script.name} failed: {p.stderr[-2000:]}")
    return np.asarray(json.loads(p.stdout)["pos"], np.float64)


def scene_dicts(sc) -> list[dict]:
    return [dict(pos=sc.pos[i].tolist(), vel=sc.vel[i].tolist(), masses=sc.masses[i].tolist(),
                 forces=sc.forces[i].tolist(), held=[int(sc.obj[i])] * sc.path.shape[1],
                 cursor=sc.path[i].tolist()) for i in range(sc.n)]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=300, help="scenes (default 300)")
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args(argv)
    if args.n < 1:
        ap.error("--n must be >= 1")
    cfg = physim.WorldConfig()
    sc = random_scenes(args.seed, args.n, 40)
    ref = physim.rollout(cfg, physim.PuckState(pos=sc.pos, vel=sc.vel), sc.masses, sc.forces,
                         sc.obj, sc.path)
    ref = np.moveaxis(np.asarray(ref.pos, np.float64), 0, 1)
    print(f"{args.n} random scenes (seed {args.seed}) against physim.rollout:")
    for name, script in ENGINES.items():
        pos = node_rollout(script, cfg, scene_dicts(sc))
        for t in (10, 40):
            e = np.linalg.norm(pos[:, :t] - ref[:, :t], axis=-1).max(axis=(1, 2))
            print(f"  {name:10s} {t:2d} frames: within 1 cm {np.mean(e < 0.01):.1%}, median "
                  f"{np.median(e):.2e} m, p99 {np.quantile(e, 0.99):.2e} m, max {e.max():.3f} m")


if __name__ == "__main__":
    main()
