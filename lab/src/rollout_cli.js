// node lab/src/rollout_cli.js < scenes.json > frames.json: roll physics.js over scenes
// ({cfg, scenes: [{pos, vel, masses, forces, held: [T], cursor: [T][2]}]}) for tests and
// the fidelity measurement; prints {pos: [scene][T][4][2], vel: ...}, the state after each step.
const P = require("./physics.js");
let text = "";
process.stdin.on("data", (d) => (text += d));
process.stdin.on("end", () => {
  const { cfg, scenes } = JSON.parse(text);
  const out = { pos: [], vel: [] };
  for (const sc of scenes) {
    let s = P.freshState(sc.pos, sc.vel);
    const pos = [], vel = [];
    for (let t = 0; t < sc.held.length; t++) {
      s = P.step(cfg, s, sc.masses, sc.forces, sc.held[t], sc.cursor[t]);
      pos.push(s.pos); vel.push(s.vel);
    }
    out.pos.push(pos); out.vel.push(vel);
  }
  process.stdout.write(JSON.stringify(out));
});
