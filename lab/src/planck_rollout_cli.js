// node lab/src/planck_rollout_cli.js < scenes.json: the same scenes as rollout_cli.js in planck.js
// (a JavaScript Box2D port), for the engine comparison of docs/lab.md. Masses are set through
// the density (mass / (pi r^2)), walls are boxes of half-thickness 0.2 m centred on the edges.
const planck = require("planck");
let text = "";
process.stdin.on("data", (d) => (text += d));
process.stdin.on("end", () => {
  const { cfg, scenes } = JSON.parse(text);
  const out = { pos: [], vel: [] };
  const r = cfg.radius, t = cfg.wall_half_thickness, W = cfg.width, H = cfg.height;
  for (const sc of scenes) {
    const world = new planck.World({ gravity: planck.Vec2(0, 0) });
    const wall = (x, y, hx, hy) => world.createBody({ position: planck.Vec2(x, y) })
      .createFixture(planck.Box(hx, hy), { restitution: cfg.restitution, friction: cfg.friction });
    wall(W / 2, 0, W / 2, t); wall(W / 2, H, W / 2, t); wall(0, H / 2, t, H / 2); wall(W, H / 2, t, H / 2);
    const bodies = sc.pos.map((p, k) => {
      const b = world.createBody({ type: "dynamic", position: planck.Vec2(p[0], p[1]), fixedRotation: true,
        linearDamping: cfg.linear_damping, allowSleep: false });
      b.createFixture(planck.Circle(r), { density: sc.masses[k] / (Math.PI * r * r),
        restitution: cfg.restitution, friction: cfg.friction });
      b.setLinearVelocity(planck.Vec2(sc.vel[k][0], sc.vel[k][1]));
      return b;
    });
    const gain = cfg.control_strength / (Math.PI * r * r);
    const pos = [], vel = [];
    for (let s = 0; s < sc.held.length; s++) {
      const held = sc.held[s];
      bodies.forEach((b, k) => b.setLinearDamping(held === k + 1 ? cfg.control_damping : cfg.linear_damping));
      if (held > 0) {
        const b = bodies[held - 1], p = b.getPosition();
        b.applyLinearImpulse(planck.Vec2(gain * (sc.cursor[s][0] - p.x), gain * (sc.cursor[s][1] - p.y)), p, true);
      }
      for (let i = 0; i < 4; i++) for (let j = i + 1; j < 4; j++) {
        const str = sc.forces[i][j];
        if (!str) continue;
        const pi = bodies[i].getPosition(), pj = bodies[j].getPosition();
        const dx = pi.x - pj.x, dy = pi.y - pj.y, d2 = dx * dx + dy * dy, d = Math.sqrt(d2);
        const mag = str * sc.masses[i] * sc.masses[j] / Math.max(d2, 4 * r * r) / d;
        bodies[j].applyForceToCenter(planck.Vec2(mag * dx, mag * dy), true);
        bodies[i].applyForceToCenter(planck.Vec2(-mag * dx, -mag * dy), true);
      }
      world.step(cfg.dt, cfg.velocity_iterations, cfg.position_iterations);
      world.clearForces();
      pos.push(bodies.map((b) => [b.getPosition().x, b.getPosition().y]));
      vel.push(bodies.map((b) => [b.getLinearVelocity().x, b.getLinearVelocity().y]));
    }
    out.pos.push(pos); out.vel.push(vel);
  }
  process.stdout.write(JSON.stringify(out));
});
