/* physim's world in the browser: one frame of physim.physics.stepper (Box2D 2.3's b2World::Step
 * for four fixed-rotation circles in a box of four static walls), written out for a single world.
 *
 * The order is docs/spec.md, section 1: contacts from the start-of-frame positions; the cursor's
 * impulse on the held puck, the pairwise forces and the Taylor-form damping; warm-started
 * sequential impulses (friction, then normal; pairs in PAIRS order, then each puck's bottom, top,
 * left, right walls); positions with the 2 m travel cap; the position solver per island with its
 * early exit; the time-of-impact pass against the walls (at most max_toi_events per puck).
 * Arithmetic is float64 (physim runs float32).
 *
 * cfg: the fields of physim.WorldConfig by their Python names (the server sends them); a pair's
 * strength s acts as force_scale * s (physim.bramley.WORLD's pi r^2 for Bramley et al.'s units).
 * A state is {pos: [[x, y] x 4], vel: [[vx, vy] x 4], pairImp: [[n, t] x 6], wallImp: [[[n, t] x 4] x 4]}.
 * Works as a classic script (window.PhysimPhysics) and as a CommonJS module (node, for tests).
 */
(function (root, factory) {
  if (typeof module === "object" && module.exports) module.exports = factory();
  else root.PhysimPhysics = factory();
})(typeof self !== "undefined" ? self : this, function () {
  "use strict";
  const N = 4;
  const PAIRS = [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]];
  const EPS = 1.1920929e-07; // FLT_EPSILON

  function walls(cfg) {
    const t = cfg.wall_half_thickness;
    return [[0, 1, t], [0, -1, -(cfg.height - t)], [1, 0, t], [-1, 0, -(cfg.width - t)]];
  }

  function freshState(pos, vel) {
    return {
      pos: pos.map((p) => [p[0], p[1]]),
      vel: vel.map((v) => [v[0], v[1]]),
      pairImp: PAIRS.map(() => [0, 0]),
      wallImp: [0, 1, 2, 3].map(() => [0, 1, 2, 3].map(() => [0, 0])),
    };
  }

  function capVelocity(cfg, v, h) {
    const tx = h * v[0], ty = h * v[1];
    const t2 = tx * tx + ty * ty;
    if (t2 > cfg.max_translation * cfg.max_translation) {
      const r = cfg.max_translation / Math.sqrt(t2);
      return [v[0] * r, v[1] * r];
    }
    return v;
  }

  function solveContact(cfg, c, vel, invM) {
    const tx = c.ny, ty = -c.nx;
    let dvx = vel[c.b][0] - (c.a === null ? 0 : vel[c.a][0]);
    let dvy = vel[c.b][1] - (c.a === null ? 0 : vel[c.a][1]);
    const vt = dvx * tx + dvy * ty;
    const maxF = cfg.friction * c.ni;
    const newT = Math.min(Math.max(c.ti - c.nm * vt, -maxF), maxF);
    let lam = newT - c.ti;
    apply(c, vel, invM, lam * tx, lam * ty);
    c.ti = newT;
    dvx = vel[c.b][0] - (c.a === null ? 0 : vel[c.a][0]);
    dvy = vel[c.b][1] - (c.a === null ? 0 : vel[c.a][1]);
    const vn = dvx * c.nx + dvy * c.ny;
    const newN = Math.max(c.ni - c.nm * (vn - c.bias), 0);
    lam = newN - c.ni;
    apply(c, vel, invM, lam * c.nx, lam * c.ny);
    c.ni = newN;
  }

  function apply(c, vel, invM, px, py) {
    if (c.a !== null) {
      vel[c.a][0] -= invM[c.a] * px;
      vel[c.a][1] -= invM[c.a] * py;
    }
    vel[c.b][0] += invM[c.b] * px;
    vel[c.b][1] += invM[c.b] * py;
  }

  function toiTargets(cfg) {
    const slop = cfg.linear_slop;
    return [Math.max(slop, cfg.polygon_radius + cfg.radius - 3 * slop), 0.25 * slop];
  }

  // b2TimeOfImpact of a puck sweeping c0 -> c1 against the face n . p = off: [touching, t]
  function faceToi(cfg, nx, ny, off, c0, c1) {
    const [target, tol] = toiTargets(cfg);
    const sep = (t) => nx * ((1 - t) * c0[0] + t * c1[0]) + ny * ((1 - t) * c0[1] + t * c1[1]) - off;
    const s0 = nx * c0[0] + ny * c0[1] - off;
    const s1 = nx * c1[0] + ny * c1[1] - off;
    const touch0 = s0 > 0 && s0 < target + tol;
    const search = s0 > 0 && !touch0 && s1 <= target - tol;
    let a1 = 0, a2 = 1, sa1 = s0, sa2 = s1, found = false, tRoot = 1;
    for (let it = 0; it < 2; it++) {
      let t;
      if (it % 2) {
        const denom = sa2 - sa1;
        t = a1 + (target - sa1) * (a2 - a1) / (denom === 0 ? 1 : denom);
      } else t = 0.5 * (a1 + a2);
      const st = sep(t);
      if (!found && Math.abs(st - target) < tol) { tRoot = t; found = true; }
      if (!found) {
        if (st > target) { a1 = t; sa1 = st; } else { a2 = t; sa2 = st; }
      }
    }
    return [touch0 || (search && found), touch0 ? 0 : tRoot];
  }

  function earliestEvent(cfg, c0, c1, alpha0) {
    const geo = walls(cfg);
    const t = cfg.wall_half_thickness;
    const lo = [t, t], hi = [cfg.width - t, cfg.height - t];
    // only the wall on the side of the sweep's midpoint, per axis (physim.physics.toi)
    const cands = [
      c0[1] + c1[1] < lo[1] + hi[1] ? 0 : 1,
      c0[0] + c1[0] < lo[0] + hi[0] ? 2 : 3,
    ];
    let best = 1, wall = 0;
    for (const w of cands) {
      const [touching, tt] = faceToi(cfg, geo[w][0], geo[w][1], geo[w][2], c0, c1);
      const alpha = touching ? Math.min(alpha0 + (1 - alpha0) * tt, 1) : 1;
      if (alpha < best) { best = alpha; wall = w; }
    }
    return [best <= 1 - 10 * EPS, best, wall];
  }

  function solveEvent(cfg, alpha, wall, sw, im) {
    const geo = walls(cfg);
    const slop = cfg.linear_slop, reach = cfg.polygon_radius + cfg.radius;
    const beta = (alpha - sw.alpha0) / (1 - sw.alpha0);
    let x = sw.c0[0] + beta * (sw.c1[0] - sw.c0[0]);
    let y = sw.c0[1] + beta * (sw.c1[1] - sw.c0[1]);
    const island = [geo[wall]];
    for (let w = 0; w < 4; w++) {
      if (w !== wall && geo[w][0] * x + geo[w][1] * y - geo[w][2] <= reach) island.push(geo[w]);
    }
    for (let it = 0; it < cfg.toi_position_iterations; it++) {
      let minSep = 0;
      for (const [nx, ny, off] of island) {
        const sep = (nx * x + ny * y - off - cfg.polygon_radius) - cfg.radius;
        minSep = Math.min(minSep, sep);
        const corr = Math.min(Math.max(cfg.toi_baumgarte * (sep + slop), -cfg.max_linear_correction), 0);
        const imp = -corr / im;
        x += im * imp * nx;
        y += im * imp * ny;
      }
      if (minSep >= -1.5 * slop) break;
    }
    const vel = [[sw.v[0], sw.v[1]]];
    const cons = island.map(([nx, ny]) => {
      const vrel = nx * sw.v[0] + ny * sw.v[1];
      return { a: null, b: 0, nx, ny, nm: 1 / im, bias: vrel < -cfg.velocity_threshold ? -cfg.restitution * vrel : 0, ni: 0, ti: 0 };
    });
    for (let it = 0; it < cfg.velocity_iterations; it++) for (const c of cons) solveContact(cfg, c, vel, [im]);
    const h = (1 - alpha) * cfg.dt;
    const v = capVelocity(cfg, vel[0], h);
    return { c0: [x, y], c1: [x + h * v[0], y + h * v[1]], v, alpha0: alpha };
  }

  /* One frame. masses [4]; forces [4][4] (symmetric strengths s); held 0 (none) or k = 1..4;
   * cursor [x, y]. Returns the next state (a new object). */
  function step(cfg, s, masses, forces, held, cursor) {
    const h = cfg.dt, r = cfg.radius;
    const invM = masses.map((m) => 1 / m);
    const px = s.pos.map((p) => [p[0], p[1]]);
    const geo = walls(cfg);
    // 1. contacts at the start of the frame
    const rr = (2 * r) * (2 * r);
    const pairTouch = PAIRS.map(([i, j]) => {
      const dx = px[j][0] - px[i][0], dy = px[j][1] - px[i][1];
      return dx * dx + dy * dy <= rr;
    });
    const reach = cfg.polygon_radius + r;
    const wallTouch = px.map((p) => geo.map(([nx, ny, off]) => nx * p[0] + ny * p[1] - off <= reach));
    // 2. cursor impulse, pairwise forces, damping
    const vel = s.vel.map((v) => [v[0], v[1]]);
    const gain = cfg.control_strength / (Math.PI * r * r);
    if (held > 0) {
      const k = held - 1;
      vel[k][0] += invM[k] * (gain * (cursor[0] - px[k][0]));
      vel[k][1] += invM[k] * (gain * (cursor[1] - px[k][1]));
    }
    const f = px.map(() => [0, 0]);
    const dmin2 = (2 * r) * (2 * r);
    const fscale = cfg.force_scale === undefined ? 1 : cfg.force_scale;
    for (const [i, j] of PAIRS) {
      const str = fscale * forces[i][j];
      if (str === 0) continue;
      const dx = px[i][0] - px[j][0], dy = px[i][1] - px[j][1];
      const d2 = dx * dx + dy * dy, d = Math.sqrt(d2);
      const mag = str * masses[i] * masses[j] / Math.max(d2, dmin2);
      const sc = d > EPS ? mag / d : 0;
      f[j][0] += sc * dx; f[j][1] += sc * dy;
      f[i][0] -= sc * dx; f[i][1] -= sc * dy;
    }
    for (let k = 0; k < N; k++) {
      const damping = held === k + 1 ? cfg.control_damping : cfg.linear_damping;
      const factor = Math.min(Math.max(1 - h * damping, 0), 1);
      vel[k][0] = (vel[k][0] + h * (invM[k] * f[k][0])) * factor;
      vel[k][1] = (vel[k][1] + h * (invM[k] * f[k][1])) * factor;
    }
    const anyTouch = pairTouch.some((t) => t) || wallTouch.some((row) => row.some((t) => t));
    let pos, pairImp, wallImp;
    if (anyTouch) {
      // 3. sequential impulses, warm started
      const cons = [];
      PAIRS.forEach(([i, j], c) => {
        if (!pairTouch[c]) return;
        const dx = px[j][0] - px[i][0], dy = px[j][1] - px[i][1];
        const d2 = dx * dx + dy * dy, ok = d2 > EPS * EPS;
        const inv = 1 / Math.sqrt(ok ? d2 : 1);
        const nx = ok ? dx * inv : 1, ny = ok ? dy * inv : 0;
        const vrel = nx * (vel[j][0] - vel[i][0]) + ny * (vel[j][1] - vel[i][1]);
        cons.push({ a: i, b: j, slot: ["pair", c], nx, ny, nm: 1 / (invM[i] + invM[j]),
          bias: vrel < -cfg.velocity_threshold ? -cfg.restitution * vrel : 0,
          ni: s.pairImp[c][0], ti: s.pairImp[c][1] });
      });
      for (let k = 0; k < N; k++) {
        geo.forEach(([nx, ny], w) => {
          if (!wallTouch[k][w]) return;
          const vrel = nx * vel[k][0] + ny * vel[k][1];
          cons.push({ a: null, b: k, slot: ["wall", k, w], nx, ny, nm: 1 / invM[k],
            bias: vrel < -cfg.velocity_threshold ? -cfg.restitution * vrel : 0,
            ni: s.wallImp[k][w][0], ti: s.wallImp[k][w][1] });
        });
      }
      for (const c of cons) {
        const tx = c.ny, ty = -c.nx;
        apply(c, vel, invM, c.ni * c.nx + c.ti * tx, c.ni * c.ny + c.ti * ty);
      }
      for (let it = 0; it < cfg.velocity_iterations; it++) for (const c of cons) solveContact(cfg, c, vel, invM);
      pairImp = PAIRS.map(() => [0, 0]);
      wallImp = [0, 1, 2, 3].map(() => [0, 1, 2, 3].map(() => [0, 0]));
      for (const c of cons) {
        if (c.slot[0] === "pair") pairImp[c.slot[1]] = [c.ni, c.ti];
        else wallImp[c.slot[1]][c.slot[2]] = [c.ni, c.ti];
      }
      // 4. positions
      pos = [];
      for (let k = 0; k < N; k++) {
        vel[k] = capVelocity(cfg, vel[k], h);
        pos.push([px[k][0] + h * vel[k][0], px[k][1] + h * vel[k][1]]);
      }
      // 5. position solver, per island, with Box2D's early exit
      const lab = [0, 1, 2, 3];
      for (let rep = 0; rep < N - 1; rep++) {
        PAIRS.forEach(([i, j], c) => {
          if (pairTouch[c]) { const m = Math.min(lab[i], lab[j]); lab[i] = m; lab[j] = m; }
        });
      }
      const done = [false, false, false, false];
      const slop = cfg.linear_slop;
      for (let it = 0; it < cfg.position_iterations; it++) {
        const minSep = [0, 0, 0, 0];
        PAIRS.forEach(([i, j], c) => {
          if (!pairTouch[c] || done[j]) return;
          const dx = pos[j][0] - pos[i][0], dy = pos[j][1] - pos[i][1];
          const len = Math.sqrt(dx * dx + dy * dy);
          const inv = len < EPS ? 1 : 1 / len;
          const nx = dx * inv, ny = dy * inv;
          const sep = (dx * nx + dy * ny - r) - r;
          const corr = Math.min(Math.max(cfg.baumgarte * (sep + slop), -cfg.max_linear_correction), 0);
          const imp = -corr / (invM[i] + invM[j]);
          pos[i][0] -= invM[i] * imp * nx; pos[i][1] -= invM[i] * imp * ny;
          pos[j][0] += invM[j] * imp * nx; pos[j][1] += invM[j] * imp * ny;
          minSep[i] = Math.min(minSep[i], sep); minSep[j] = Math.min(minSep[j], sep);
        });
        for (let k = 0; k < N; k++) {
          if (done[k]) continue;
          geo.forEach(([nx, ny, off], w) => {
            if (!wallTouch[k][w]) return;
            const sep = (nx * pos[k][0] + ny * pos[k][1] - off - cfg.polygon_radius) - r;
            const corr = Math.min(Math.max(cfg.baumgarte * (sep + slop), -cfg.max_linear_correction), 0);
            const imp = -corr / invM[k];
            pos[k][0] += invM[k] * imp * nx; pos[k][1] += invM[k] * imp * ny;
            minSep[k] = Math.min(minSep[k], sep);
          });
        }
        const islandMin = [0, 1, 2, 3].map((k) => {
          let m = minSep[k];
          for (let q = 0; q < N; q++) if (q !== k && lab[q] === lab[k]) m = Math.min(m, minSep[q]);
          return m;
        });
        for (let k = 0; k < N; k++) done[k] = done[k] || islandMin[k] >= -3 * slop;
      }
    } else {
      pos = [];
      for (let k = 0; k < N; k++) {
        vel[k] = capVelocity(cfg, vel[k], h);
        pos.push([px[k][0] + h * vel[k][0], px[k][1] + h * vel[k][1]]);
      }
      pairImp = PAIRS.map(() => [0, 0]);
      wallImp = [0, 1, 2, 3].map(() => [0, 1, 2, 3].map(() => [0, 0]));
    }
    // 6. time of impact against the walls
    const [target, tol] = toiTargets(cfg);
    for (let k = 0; k < N; k++) {
      let near = false;
      for (const [nx, ny, off] of geo) {
        const sd = Math.min(nx * px[k][0] + ny * px[k][1], nx * pos[k][0] + ny * pos[k][1]) - off;
        if (sd < target + tol) near = true;
      }
      if (!near) continue;
      let sw = { c0: px[k], c1: pos[k], v: vel[k], alpha0: 0 };
      for (let e = 0; e < cfg.max_toi_events; e++) {
        const [event, alpha, wall] = earliestEvent(cfg, sw.c0, sw.c1, sw.alpha0);
        if (!event) break;
        sw = solveEvent(cfg, alpha, wall, sw, invM[k]);
      }
      pos[k] = sw.c1;
      vel[k] = sw.v;
    }
    return { pos, vel, pairImp, wallImp };
  }

  /* The puck under the cursor: 1..4 (the nearest whose centre is within one radius), or 0.
   * With the button down and nothing held, that puck is grabbed (physim.mouse.grab). */
  function pickPuck(cfg, pos, cursor) {
    let best = -1, bestD = Infinity;
    for (let k = 0; k < N; k++) {
      const d = Math.hypot(pos[k][0] - cursor[0], pos[k][1] - cursor[1]);
      if (d < bestD) { bestD = d; best = k; }
    }
    return bestD <= cfg.radius ? best + 1 : 0;
  }

  function grab(cfg, held, button, pos, cursor) {
    if (!button) return 0;
    return held > 0 ? held : pickPuck(cfg, pos, cursor);
  }

  return { PAIRS, walls, freshState, step, grab, pickPuck };
});
