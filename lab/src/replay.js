/* The researcher's replay page: any stored trial (complete or not), frame by frame, with the
 * cursor and the held puck. Below it, the observer's curves for the trial come from
 * GET /api/admin/trials/{id}/scores: the rows of score_humans' windows.csv for that trial
 * (the server's --scores DIR; rows whose "game" is "lab:<id>"); every numeric column whose
 * name holds "entropy", "bits" or "p_truth" is drawn, each scaled to its own largest value,
 * against the column "frame" (or the row number). Until scores exist the panel says so. */
(function () {
  "use strict";
  const $ = (id) => document.getElementById(id);
  const tokenBox = $("token");
  tokenBox.value = sessionStorage.getItem("physim-lab-researcher") || "";
  let trial = null, frame = 0, timer = null;
  const get = async (path) => {
    const r = await fetch(path, { headers: { Authorization: `Bearer ${tokenBox.value}` } });
    const body = r.headers.get("content-type").includes("json") ? await r.json() : await r.text();
    if (!r.ok) throw new Error(body.detail || `HTTP ${r.status}`);
    return body;
  };
  const show = () => {
    if (!trial) return;
    const f = trial.frames[frame];
    const pos = [0, 1, 2, 3].map((k) => [f[5 + 2 * k], f[6 + 2 * k]]);
    const ctx = $("world").getContext("2d");
    const passive = frame < trial.spec.passive_frames;
    PhysimDraw.draw(ctx, trial.world_config, 100, pos, [f[1], f[2]], f[4], trial.spec.question, passive ? "passive" : "");
    ctx.beginPath(); ctx.arc(f[1] * 100, f[2] * 100, 4, 0, 2 * Math.PI);
    ctx.fillStyle = f[3] ? "#111" : "#888"; ctx.fill();
    $("frame").textContent = `frame ${frame} / ${trial.frames.length - 1}, ${(f[0] / 1000).toFixed(2)} s, held ${f[4] || "none"}`;
    $("slider").value = frame;
    drawScores();
  };
  let scores = null;
  const drawScores = () => {
    const c = $("scores"), ctx = c.getContext("2d");
    ctx.clearRect(0, 0, c.width, c.height);
    if (!scores || !scores.length) return;
    const cols = Object.keys(scores[0]).filter((k) => /entropy|bits|p_truth/.test(k) && scores.every((r) => isFinite(parseFloat(r[k]))));
    const xs = scores.map((r, i) => (r.frame !== undefined ? parseFloat(r.frame) : i));
    const xmax = Math.max(...xs, trial.frames.length - 1);
    const colors = ["#29335c", "#e4572e", "#669bbc", "#f3a712"];
    cols.forEach((k, j) => {
      const ymax = Math.max(1e-9, ...scores.map((r) => parseFloat(r[k])));
      ctx.beginPath();
      scores.forEach((r, i) => {
        const x = (xs[i] / xmax) * c.width, y = c.height - (parseFloat(r[k]) / ymax) * (c.height - 10);
        if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y);
      });
      ctx.strokeStyle = colors[j % 4]; ctx.lineWidth = 2; ctx.stroke();
      ctx.fillStyle = colors[j % 4]; ctx.fillText(k, 8, 14 + 12 * j);
    });
    const x = (frame / xmax) * c.width;
    ctx.beginPath(); ctx.moveTo(x, 0); ctx.lineTo(x, c.height); ctx.strokeStyle = "#aaa"; ctx.lineWidth = 1; ctx.stroke();
  };
  const load = async (id) => {
    sessionStorage.setItem("physim-lab-researcher", tokenBox.value);
    $("msg").textContent = "";
    try {
      trial = await get(`/api/admin/trials/${id}`);
    } catch (e) { $("msg").textContent = e.message; return; }
    frame = 0;
    $("slider").max = trial.frames.length - 1;
    $("info").textContent = `trial ${trial.id}: ${trial.participant}, ${trial.spec.task}, ${trial.status}, answer ${JSON.stringify(trial.answer)}`;
    scores = null;
    try {
      scores = (await get(`/api/admin/trials/${id}/scores`)).rows;
      $("scoremsg").textContent = `${scores.length} windows scored`;
    } catch (e) { $("scoremsg").textContent = e.message; }
    show();
  };
  $("load").addEventListener("click", () => load($("trial").value));
  $("slider").addEventListener("input", () => { frame = Number($("slider").value); show(); });
  $("play").addEventListener("click", () => {
    if (timer) { clearInterval(timer); timer = null; $("play").textContent = "Play"; return; }
    $("play").textContent = "Pause";
    timer = setInterval(() => {
      if (!trial || frame >= trial.frames.length - 1) { clearInterval(timer); timer = null; $("play").textContent = "Play"; return; }
      frame++; show();
    }, 1000 / 60);
  });
  const list = async () => {
    try {
      const csv = await get("/api/admin/trials.csv");
      const ids = csv.trim().split("\n").slice(1).map((l) => l.split(",")[0]);
      $("trials").innerHTML = ids.length ? "Committed trials: " + ids.map((i) => `<a href="#" data-id="${i}">${i}</a>`).join("") : "";
      $("trials").querySelectorAll("a").forEach((a) => a.addEventListener("click", (ev) => { ev.preventDefault(); $("trial").value = a.dataset.id; load(a.dataset.id); }));
    } catch (e) { /* no token yet */ }
  };
  tokenBox.addEventListener("change", list);
  const q = new URLSearchParams(location.search);
  list().then(() => { if (q.get("trial")) { $("trial").value = q.get("trial"); load(q.get("trial")); } });
})();
