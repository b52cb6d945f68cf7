"""Bot participants: ``python -m experiments.lab_bot --url URL --participants N [--policy random|scripted]``.

Each bot plays a study through the same HTTP protocol as the page (experiments/lab/app.py):
it joins, asks for its next trial until none is left, simulates the trial in physim (the
passive window, then its policy, one 10-frame window at a time, under the trial's true masses
and forces), uploads the frames in 60-frame chunks and commits a judgment. All bots run at once
(asyncio, one HTTP client each).

Policies: ``random`` moves the cursor at a random velocity each window and presses or releases
the button at random (MouseEnv's random actions); ``scripted`` goes to a puck, grabs it, drags
it through another puck and lets go, again and again. Answers are random valid ones.

``--pace realtime`` sends a chunk per 60 frames' worth of wall time (1 s), as a page does;
``--pace fast`` (default) sends them back to back. ``--trials K`` stops each bot after K trials.
A broken connection is retried (about 20 s); a trial the server refuses as incomplete (it
restarted mid-trial) is played again from ``/api/next``, as the page does. It prints the trials
committed, the chunks sent, the p50 / p99 upload latency seen by the bots
and the server's own time on each upload (its ``Server-Timing`` header), and exits 1 if any
request failed.
"""

from __future__ import annotations

import argparse
import asyncio
import functools
import sys
import time

import httpx
import jax
import numpy as np

import physim
from physim.mouse import MAX_CURSOR_SPEED

WINDOW = 10
CHUNK = 60
RETRIES = 12  # a broken connection is retried for about 20 s (a server restarting)
LOW, HIGH = np.array([0.25, 0.25]), np.array([5.75, 3.75])


@functools.partial(jax.jit, static_argnums=0)
def _window(cfg, s, masses, forces, held, cursor):
    """len(cursor) steps with one held puck: (final state, positions, velocities after each)."""
    def body(s, c):
        s = physim.step(cfg, s, masses, forces, held, c)
        return s, (s.pos, s.vel)
    s, (p, v) = jax.lax.scan(body, s, cursor)
    return s, p, v


class Policy:
    """One window's cursor velocity (m / frame) and button from the state."""

    def __init__(self, kind: str, rng: np.random.Generator):
        self.kind, self.rng = kind, rng
        self.pair = None
        self.hold = 0

    def __call__(self, pos, cursor, held):
        if self.kind == "random":
            v = self.rng.uniform(-1, 1, 2) * MAX_CURSOR_SPEED
            return v, bool(self.rng.random() < 0.5)
        if self.pair is None:
            self.pair = self.rng.choice(4, 2, replace=False)
            self.hold = 0
        g, o = self.pair
        if held == 0:
            aim = pos[g]
            if np.linalg.norm(aim - cursor) < 0.2:
                return np.zeros(2), True  # on the puck: press
            return _towards(cursor, aim, 0.15), False
        self.hold += 1
        aim = pos[o] + (pos[o] - pos[held - 1]) * 0.8
        if self.hold > 6:
            self.pair = None
            return np.zeros(2), False  # let go
        return _towards(cursor, aim, 0.12), True


def _towards(cursor, aim, speed):
    """The cursor velocity (m / frame) that reaches ``aim`` in one window, at most ``speed``."""
    d = np.asarray(aim) - cursor
    n = np.linalg.norm(d)
    return d / WINDOW if n <= WINDOW * speed else d / n * speed


def grab(held, button, pos, cursor, radius=0.25) -> int:
    """physim.mouse.grab on host numpy: keep, pick the puck under the cursor, or release."""
    if not button:
        return 0
    if held:
        return held
    d = np.linalg.norm(pos - cursor, axis=-1)
    return int(np.argmin(d)) + 1 if d.min() <= radius else 0


def simulate(spec: dict, policy: Policy, cfg: physim.WorldConfig) -> np.ndarray:
    """The trial's rows [T, 21] (store.FRAME_COLUMNS) in the world ``cfg``, at physim's frame
    times."""
    masses = np.asarray(spec["masses"], np.float32)
    forces = np.asarray(spec["forces"], np.float32)
    s = physim.PuckState(pos=np.asarray(spec["pos"], np.float32),
                         vel=np.asarray(spec["vel"], np.float32)).with_solver_state()
    passive, total = spec["passive_frames"], spec["passive_frames"] + spec["trial_frames"]
    rows, cursor, held, n = [], LOW.copy(), 0, 0
    pos, vel = np.asarray(s.pos), np.asarray(s.vel)
    while n < total:
        k = min(WINDOW, total - n)
        if n < passive:
            k = min(k, passive - n)
            v, button, held = np.zeros(2), False, 0
        else:
            v, button = policy(pos, cursor, held)
            held = grab(held, button, pos, cursor)
        path = np.clip(cursor + np.arange(1, k + 1)[:, None] * v, LOW, HIGH)
        s, p, vv = _window(cfg, s, masses, forces, np.int32(held), path.astype(np.float32))
        p, vv = np.asarray(p), np.asarray(vv)
        for i in range(k):  # row i: the state before step i and what step i applies
            rows.append(np.concatenate([[(n + i) * 1000.0 / 60.0, *path[i], float(button),
                                         float(held)], (pos if i == 0 else p[i - 1]).ravel(),
                                        (vel if i == 0 else vv[i - 1]).ravel()]))
        pos, vel, cursor = p[-1], vv[-1], path[-1]
        n += k
    rows.append(np.concatenate([[n * 1000.0 / 60.0, *cursor, 0.0, 0.0], pos.ravel(),
                                vel.ravel()]))
    return np.asarray(rows)


class Failed(Exception):
    """A request the server refused, or that could not be sent after retries."""


class Lost(Exception):
    """The server marked the trial incomplete (it restarted mid-trial)."""


def random_answer(spec: dict, rng) -> dict:
    if spec["question"] == "ab":
        return {"choice": str(rng.choice(spec["choices"]))}
    if spec["task"] == "mass":
        values = (1, 2) if spec["world"] == "bramley2018" else (1, 2, 3)
        return {"masses": [int(rng.choice(values)) for _ in range(4)]}
    return {"forces": [str(rng.choice(["attract", "none", "repel"])) for _ in range(6)]}


async def bot(url: str, i: int, args, stats: dict, transport=None) -> None:
    rng = np.random.default_rng([args.seed, i])
    policy = Policy(args.policy, rng)
    async with httpx.AsyncClient(base_url=url, timeout=60, transport=transport) as client:
        async def call(method, path, **kw):
            """One request, retried on a broken connection (uploads and commits may be sent
            again unchanged); a refusal is recorded and ends this bot."""
            for attempt in range(RETRIES):
                t0 = time.perf_counter()
                try:
                    r = await client.request(method, path, **kw)
                    break
                except httpx.TransportError as e:
                    stats["retries"] += 1
                    if attempt == RETRIES - 1:
                        raise Failed(f"bot {i} {method} {path}: {e!r}") from None
                    await asyncio.sleep(min(2.0, 0.5 * (attempt + 1)))
            dt = time.perf_counter() - t0
            if r.status_code == 409 and "incomplete" in r.text:
                raise Lost(r.json()["detail"])
            if r.status_code >= 400:
                raise Failed(f"bot {i} {method} {path}: {r.status_code} {r.text[:200]}")
            timing = r.headers.get("server-timing", "")
            if timing.startswith("app;dur="):
                stats["server"].append(float(timing[8:]) / 1000)
            return r.json(), dt

        try:
            study, _ = await call("GET", "/api/study")
            cfg = physim.WorldConfig(**study["world_config"])
            joined, _ = await call("POST", "/api/participants",
                                   json={"browser": {"userAgent": f"lab_bot/{args.policy}"}})
            auth = {"Authorization": f"Bearer {joined['token']}"}
            played = 0
            while args.trials is None or played < args.trials:
                nxt, _ = await call("GET", "/api/next", headers=auth)
                if nxt["done"]:
                    break
                tr = nxt["trial"]
                rows = await asyncio.to_thread(simulate, tr["spec"], policy, cfg)
                try:
                    for seq, start in enumerate(range(0, len(rows), CHUNK)):
                        body = {"seq": seq, "start": start,
                                "frames": rows[start:start + CHUNK].tolist()}
                        _, dt = await call("POST", f"/api/trials/{tr['id']}/frames", json=body,
                                           headers=auth)
                        stats["latency"].append(dt)
                        stats["upload_server"].append(stats["server"][-1])
                        if args.pace == "realtime":
                            await asyncio.sleep(CHUNK / 60.0)
                    await call("POST", f"/api/trials/{tr['id']}/commit", headers=auth, json={
                        "n_frames": len(rows), "answer": random_answer(tr["spec"], rng),
                        "confidence": int(rng.integers(0, 101)),
                        "client": {"bot": args.policy}})
                except Lost:  # the server restarted mid-trial: play the slot again, as a page
                    stats["restarted"] += 1
                    continue
                played += 1
                stats["trials"] += 1
        except Failed as e:
            stats["errors"].append(str(e))


async def run(args, transport=None) -> dict:
    """All bots at once; ``transport``: an httpx transport (an in-process app in tests)."""
    stats = {"trials": 0, "latency": [], "server": [], "upload_server": [], "errors": [],
             "retries": 0, "restarted": 0}
    await asyncio.gather(*(bot(args.url.rstrip("/"), i, args, stats, transport)
                           for i in range(args.participants)))
    return stats


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", required=True, help="the study server, e.g. http://127.0.0.1:8000")
    ap.add_argument("--participants", type=int, required=True)
    ap.add_argument("--policy", choices=("random", "scripted"), default="scripted")
    ap.add_argument("--trials", type=int, default=None, help="at most K trials per bot")
    ap.add_argument("--pace", choices=("fast", "realtime"), default="fast")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.participants < 1:
        ap.error("--participants must be >= 1")
    if args.trials is not None and args.trials < 1:
        ap.error("--trials must be >= 1")
    return args


def main(argv=None) -> None:
    args = parse_args(argv)
    t0 = time.time()
    stats = asyncio.run(run(args))
    lat = np.asarray(stats["latency"]) * 1000
    print(f"{args.participants} bots ({args.policy}, {args.pace}): {stats['trials']} trials "
          f"committed, {len(lat)} chunks in {time.time() - t0:.1f} s, {stats['retries']} "
          f"requests sent again after a broken connection, {stats['restarted']} trials played "
          f"again after the server lost them")
    if len(lat):
        print(f"  upload latency (request to response, at the bots) p50 {np.median(lat):.1f} ms, "
              f"p99 {np.quantile(lat, 0.99):.1f} ms, max {lat.max():.1f} ms")
    srv = np.asarray(stats["upload_server"]) * 1000
    if len(srv):
        print(f"  the server's own time on an upload (Server-Timing) p50 {np.median(srv):.1f} ms, "
              f"p99 {np.quantile(srv, 0.99):.1f} ms")
    for e in stats["errors"][:10]:
        print("  error:", e, file=sys.stderr)
    if stats["errors"]:
        sys.exit(1)


if __name__ == "__main__":
    main()
