// node lab/src/box2d_wasm_rollout_cli.js < scenes.json: the scenes of rollout_cli.js in
// box2d-wasm (Box2D 2.4.1 compiled to WebAssembly), for the engine comparison of docs/lab.md.
// Masses through the density (mass / (pi r^2)), walls boxes of half-thickness 0.2 m on the edges.
const fs = require("fs");
const path = require("path");
const Box2DFactory = require("box2d-wasm/dist/umd/Box2D.js");
// node's fetch cannot load a file path: hand emscripten the wasm bytes
const WASM = path.join(path.dirname(require.resolve("box2d-wasm/dist/umd/Box2D.js")), "Box2D.wasm");
let text = "";
process.stdin.on("data", (d) => (text += d));
process.stdin.on("end", async () => {
  const B = await Box2DFactory({ wasmBinary: fs.readFileSync(WASM) });
  const { cfg, scenes } = JSON.parse(text);
  const out = { pos: [], vel: [] };
  const r = cfg.radius, t = cfg.wall_half_thickness, W = cfg.width, H = cfg.height;
  const fscale = cfg.force_scale === undefined ? 1 : cfg.force_scale;
  const v2 = (x, y) => new B.b2Vec2(x, y);
  for (const sc of scenes) {
    const world = new B.b2World(v2(0, 0));
    const wall = (x, y, hx, hy) => {
      const bd = new B.b2BodyDef();
      bd.set_position(v2(x, y));
      const body = world.CreateBody(bd);
      const shape = new B.b2PolygonShape();
      shape.SetAsBox(hx, hy);
      const fd = new B.b2FixtureDef();
      fd.set_shape(shape); fd.set_restitution(cfg.restitution); fd.set_friction(cfg.friction);
      body.CreateFixture(fd);
    };
    wall(W / 2, 0, W / 2, t); wall(W / 2, H, W / 2, t); wall(0, H / 2, t, H / 2); wall(W, H / 2, t, H / 2);
    const bodies = sc.pos.map((p, k) => {
      const bd = new B.b2BodyDef();
      bd.set_type(B.b2_dynamicBody);
      bd.set_position(v2(p[0], p[1]));
      bd.set_fixedRotation(true);
      bd.set_allowSleep(false);
      bd.set_linearDamping(cfg.linear_damping);
      const body = world.CreateBody(bd);
      const shape = new B.b2CircleShape();
      shape.set_m_radius(r);
      const fd = new B.b2FixtureDef();
      fd.set_shape(shape); fd.set_density(sc.masses[k] / (Math.PI * r * r));
      fd.set_restitution(cfg.restitution); fd.set_friction(cfg.friction);
      body.CreateFixture(fd);
      body.SetLinearVelocity(v2(sc.vel[k][0], sc.vel[k][1]));
      return body;
    });
    const gain = cfg.control_strength / (Math.PI * r * r);
    const pos = [], vel = [];
    for (let s = 0; s < sc.held.length; s++) {
      const held = sc.held[s];
      bodies.forEach((b, k) => b.SetLinearDamping(held === k + 1 ? cfg.control_damping : cfg.linear_damping));
      if (held > 0) {
        const b = bodies[held - 1], p = b.GetPosition();
        b.ApplyLinearImpulse(v2(gain * (sc.cursor[s][0] - p.get_x()), gain * (sc.cursor[s][1] - p.get_y())), b.GetPosition(), true);
      }
      for (let i = 0; i < 4; i++) for (let j = i + 1; j < 4; j++) {
        const str = fscale * sc.forces[i][j];
        if (!str) continue;
        const pi = bodies[i].GetPosition(), pj = bodies[j].GetPosition();
        const dx = pi.get_x() - pj.get_x(), dy = pi.get_y() - pj.get_y(), d2 = dx * dx + dy * dy, d = Math.sqrt(d2);
        const mag = str * sc.masses[i] * sc.masses[j] / Math.max(d2, 4 * r * r) / d;
        bodies[j].ApplyForceToCenter(v2(mag * dx, mag * dy), true);
        bodies[i].ApplyForceToCenter(v2(-mag * dx, -mag * dy), true);
      }
      world.Step(cfg.dt, cfg.velocity_iterations, cfg.position_iterations);
      world.ClearForces();
      pos.push(bodies.map((b) => [b.GetPosition().get_x(), b.GetPosition().get_y()]));
      vel.push(bodies.map((b) => [b.GetLinearVelocity().get_x(), b.GetLinearVelocity().get_y()]));
    }
    B.destroy(world);
    out.pos.push(pos); out.vel.push(vel);
  }
  process.stdout.write(JSON.stringify(out));
});
