/* Drawing the puck world on a canvas (the trial plugin and the replay page share it).
 * draw(ctx, cfg, scale, pos, cursor, held, question, phase): cfg has WorldConfig's fields,
 * scale is pixels per metre, pos [4][2], cursor [x, y] or null, held 0..4, question "each"
 * (pucks labelled 1..4) or "ab" (A, B and two grey distractors), phase "passive" dims the box. */
(function (root) {
  "use strict";
  const COLORS = ["#e4572e", "#29335c", "#f3a712", "#669bbc"];
  function label(question, k) {
    if (question === "ab") return k === 0 ? "A" : k === 1 ? "B" : "";
    return String(k + 1);
  }
  function draw(ctx, cfg, scale, pos, cursor, held, question, phase) {
    const W = cfg.width * scale, H = cfg.height * scale, t = cfg.wall_half_thickness * scale;
    ctx.fillStyle = "#3a3a3a";
    ctx.fillRect(0, 0, W, H);
    ctx.fillStyle = phase === "passive" ? "#ecebe4" : "#fbfaf5";
    ctx.fillRect(t, t, W - 2 * t, H - 2 * t);
    for (let k = 0; k < 4; k++) {
      const x = pos[k][0] * scale, y = pos[k][1] * scale;
      ctx.beginPath();
      ctx.arc(x, y, cfg.radius * scale, 0, 2 * Math.PI);
      ctx.fillStyle = question === "ab" && k > 1 ? "#9a9a9a" : COLORS[k];
      ctx.fill();
      if (held === k + 1) { ctx.lineWidth = 3; ctx.strokeStyle = "#111"; ctx.stroke(); }
      ctx.fillStyle = "#fff";
      ctx.font = `bold ${Math.round(0.22 * scale)}px sans-serif`;
      ctx.textAlign = "center"; ctx.textBaseline = "middle";
      ctx.fillText(label(question, k), x, y);
    }
    if (held > 0 && cursor) {
      ctx.beginPath();
      ctx.moveTo(pos[held - 1][0] * scale, pos[held - 1][1] * scale);
      ctx.lineTo(cursor[0] * scale, cursor[1] * scale);
      ctx.lineWidth = 1.5; ctx.strokeStyle = "#111"; ctx.stroke();
    }
  }
  root.PhysimDraw = { draw, label, COLORS };
})(typeof self !== "undefined" ? self : this);
