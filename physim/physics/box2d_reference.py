"""The same puck world in pybox2d (Box2D 2.3.10): the reference physim is tested against.

Needs the ``box2d`` wheel (``pip install -e .[test]``). One world at a time, in plain Python:
this is the engine of the paper's original code, used by the fidelity tests and the
benchmark, never on a hot path.
"""

from __future__ import annotations

import numpy as np

from physim.physics.config import WorldConfig
from physim.physics.state import PAIRS


def _box2d():
    try:
        import Box2D  # noqa: F401
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("physim.physics.box2d_reference needs pybox2d: pip install -e '.[test]' "
                          "(package 'box2d')") from e
    return Box2D


class Box2DWorld:
    """Four pucks in the walled arena, with physim's force and cursor semantics.

    pos, vel: [4, 2]; masses [4]; forces [4, 4] (symmetric, zero diagonal).
    """

    def __init__(self, cfg: WorldConfig, pos, vel, masses, forces):
        b2 = _box2d()
        self.cfg = cfg
        self.forces = np.asarray(forces, np.float64)
        self.masses = np.asarray(masses, np.float64)
        self.world = b2.b2World(gravity=(0.0, 0.0), doSleep=False)
        w, h, t = cfg.width, cfg.height, cfg.wall_half_thickness
        for centre, half in (((w / 2, 0.0), (w / 2, t)), ((w / 2, h), (w / 2, t)),
                             ((0.0, h / 2), (t, h / 2)), ((w, h / 2), (t, h / 2))):
            body = self.world.CreateStaticBody(position=centre)
            body.CreatePolygonFixture(box=half, friction=cfg.friction,
                                      restitution=cfg.restitution)
        self.pucks = []
        for k in range(4):
            body = self.world.CreateDynamicBody(position=tuple(map(float, pos[k])),
                                                fixedRotation=True,
                                                linearDamping=cfg.linear_damping)
            body.CreateCircleFixture(radius=cfg.radius, density=1.0, friction=cfg.friction,
                                     restitution=cfg.restitution)
            body.massData = b2.b2MassData(mass=float(self.masses[k]), center=(0.0, 0.0), I=0.0)
            body.linearVelocity = tuple(map(float, vel[k]))
            self.pucks.append(body)

    def positions(self) -> np.ndarray:
        return np.array([[b.position.x, b.position.y] for b in self.pucks])

    def velocities(self) -> np.ndarray:
        return np.array([[b.linearVelocity.x, b.linearVelocity.y] for b in self.pucks])

    def step(self, obj: int, cursor) -> None:
        """One frame: pairwise forces, the cursor impulse and damping, then Box2D's Step."""
        cfg = self.cfg
        p = self.positions()
        dmin2 = cfg.force_min_distance**2
        for i, j in PAIRS:
            s = self.forces[i, j]
            if s == 0.0:
                continue
            d = p[i] - p[j]
            dist = float(np.hypot(*d))
            if dist <= 1.1920929e-07:
                continue
            mag = cfg.force_scale * s * self.masses[i] * self.masses[j] / max(dist * dist, dmin2)
            f = mag * d / dist  # on j, towards i
            self.pucks[j].ApplyForceToCenter((float(f[0]), float(f[1])), True)
            self.pucks[i].ApplyForceToCenter((float(-f[0]), float(-f[1])), True)
        controlled = None
        if obj:
            controlled = self.pucks[obj - 1]
            j = cfg.control_gain * (np.asarray(cursor, np.float64) - p[obj - 1])
            controlled.ApplyLinearImpulse((float(j[0]), float(j[1])), controlled.worldCenter,
                                          True)
            controlled.linearDamping = cfg.control_damping
        self.world.Step(cfg.dt, cfg.velocity_iterations, cfg.position_iterations)
        self.world.ClearForces()
        if controlled is not None:
            controlled.linearDamping = cfg.linear_damping


def box2d_rollout(cfg: WorldConfig, pos, vel, masses, forces, obj, cursor_path):
    """A fresh pybox2d world stepped along cursor_path [T, 2]: (pos, vel) each [T, 4, 2].

    obj: the controlled puck (0 none, k = puck k), one int for all T frames or int [T], one
    per frame.
    """
    world = Box2DWorld(cfg, pos, vel, masses, forces)
    path = np.asarray(cursor_path)
    objs = np.broadcast_to(np.asarray(obj, np.int64), path.shape[:1])
    ps, vs = [], []
    for o, c in zip(objs, path):
        world.step(int(o), c)
        ps.append(world.positions())
        vs.append(world.velocities())
    return np.stack(ps), np.stack(vs)
