/* jsPsych 8 plugin "puck-world": one trial of the puck world, then its judgment.
 *
 * The passive window plays (nothing can be grabbed), then the person holds the mouse button over
 * a puck to grab it, drags it and lets go. The world steps at a fixed dt (1/60 s) whatever the
 * display's rate: an animation frame runs as many steps as the time since the last one holds
 * (several on a slow display, none on a fast one). Every step is recorded as one row
 *   [time_ms, cursor_x, cursor_y, button, held, x1, y1, ..., x4, y4, vx1, vy1, ..., vx4, vy4]
 * where the row's cursor and held puck are what the step from this row's state applies
 * (physim.gamelog's convention); the last row is the final state (held 0).
 *
 * Parameters (docs/lab.md, "The plugin"):
 *   spec          the trial: pos, vel [4][2], masses [4], forces [4][4], task ("mass" | "force"),
 *                 question ("each" | "ab"), choices (for "ab"), passive_frames, trial_frames,
 *                 practice; or null with load_trial
 *   load_trial    async () => ({spec, id, index, n_trials}) or null (no trial left: the plugin
 *                 ends at once with data.done = true)
 *   world_config  physim.WorldConfig's fields (the server's GET /api/study gives them)
 *   chunk_frames  rows per upload chunk (default 60, one second)
 *   on_chunk      async ({seq, start, frames}, trialId) => void: called in order while the trial
 *                 runs; retried on failure
 *   on_commit     async (data, trialId) => void: awaited before the trial ends (the judgment)
 *   px_per_m      canvas pixels per metre (default 100: a 600 x 400 canvas)
 *   max_steps_per_frame  steps one animation frame may run at most (default 30); past that the
 *                 world falls behind the wall clock
 * Data: done, trial_id, frames (rows), answer, confidence, frame_ms (intervals between animation
 * frames), steps_per_frame (histogram), rt_judgment_ms; restart = true (and nothing else) when
 * the server refused the trial as incomplete (it restarted mid-trial): play the slot again.
 */
var jsPsychPuckWorld = (function (jspsych) {
  "use strict";
  const P = window.PhysimPhysics;
  const info = {
    name: "puck-world",
    version: "0.1.0",
    parameters: {
      spec: { type: jspsych.ParameterType.OBJECT, default: null },
      load_trial: { type: jspsych.ParameterType.FUNCTION, default: null },
      world_config: { type: jspsych.ParameterType.OBJECT, default: undefined },
      chunk_frames: { type: jspsych.ParameterType.INT, default: 60 },
      on_chunk: { type: jspsych.ParameterType.FUNCTION, default: null },
      on_commit: { type: jspsych.ParameterType.FUNCTION, default: null },
      px_per_m: { type: jspsych.ParameterType.FLOAT, default: 100 },
      max_steps_per_frame: { type: jspsych.ParameterType.INT, default: 30 },
    },
    data: {
      done: { type: jspsych.ParameterType.BOOL },
      trial_id: { type: jspsych.ParameterType.INT },
      frames: { type: jspsych.ParameterType.COMPLEX },
      answer: { type: jspsych.ParameterType.OBJECT },
      confidence: { type: jspsych.ParameterType.FLOAT },
      frame_ms: { type: jspsych.ParameterType.COMPLEX },
    },
  };
  const PAIR_NAMES = ["1-2", "1-3", "1-4", "2-3", "2-4", "3-4"];
  const CURSOR_BOX = [0.25, 5.75, 0.25, 3.75]; // physim.actions.clip_cursor
  const draw = (ctx, cfg, scale, s, cursor, held, spec, phase) =>
    window.PhysimDraw.draw(ctx, cfg, scale, s.pos, cursor, held, spec.question, phase);

  function row(time, cursor, button, held, s) {
    const r = [time, cursor[0], cursor[1], button ? 1 : 0, held];
    for (let k = 0; k < 4; k++) r.push(s.pos[k][0], s.pos[k][1]);
    for (let k = 0; k < 4; k++) r.push(s.vel[k][0], s.vel[k][1]);
    return r;
  }

  async function retrying(fn, tries = 6) {
    for (let i = 0; ; i++) {
      try { return await fn(); } catch (e) {
        if (i + 1 >= tries || (e && e.fatal)) throw e;
        await new Promise((r) => setTimeout(r, 500 * (i + 1)));
      }
    }
  }

  class PuckWorldPlugin {
    constructor(jsPsych) { this.jsPsych = jsPsych; }

    async trial(el, trial) {
      let spec = trial.spec, trialId = null, header = "";
      if (!spec && trial.load_trial) {
        el.innerHTML = "<p>Loading the next trial...</p>";
        let got;
        try { got = await retrying(() => trial.load_trial()); } catch (e) {
          el.innerHTML = `<p>The study server cannot be reached (${e.message || e}). Reload the page to go on where you were.</p>`;
          return;
        }
        if (!got) { el.innerHTML = ""; this.jsPsych.finishTrial({ done: true }); return; }
        spec = got.spec; trialId = got.id;
        header = `Trial ${got.index + 1} of ${got.n_trials}`;
      }
      const cfg = trial.world_config;
      const data = await this.play(el, trial, cfg, spec, trialId, header);
      el.innerHTML = "";
      this.jsPsych.finishTrial(data);
    }

    play(el, trial, cfg, spec, trialId, header) {
      return new Promise((resolve) => {
        const scale = trial.px_per_m;
        const dpr = window.devicePixelRatio || 1;
        el.innerHTML = `<div class="pw-wrap"><div class="pw-head"><span>${header}${spec.practice ? " (practice)" : ""}</span>
          <span id="pw-status">Watch</span></div>
          <canvas id="pw-canvas" style="width:${cfg.width * scale}px;height:${cfg.height * scale}px;touch-action:none;cursor:crosshair"></canvas>
          <div class="pw-bar"><div id="pw-progress"></div></div><div id="pw-judge"></div></div>`;
        const canvas = el.querySelector("#pw-canvas");
        canvas.width = Math.round(cfg.width * scale * dpr);
        canvas.height = Math.round(cfg.height * scale * dpr);
        const ctx = canvas.getContext("2d");
        ctx.scale(dpr, dpr);
        const status = el.querySelector("#pw-status"), bar = el.querySelector("#pw-progress");
        const total = spec.passive_frames + spec.trial_frames;
        let s = P.freshState(spec.pos, spec.vel);
        let cursor = [CURSOR_BOX[0], CURSOR_BOX[2]], button = false, held = 0, n = 0;
        const rows = [], frameMs = [], stepsHist = {};
        let sent = 0, seq = 0, chain = Promise.resolve(), uploadError = null;
        const toWorld = (ev) => {
          const r = canvas.getBoundingClientRect();
          const x = (ev.clientX - r.left) * cfg.width / r.width, y = (ev.clientY - r.top) * cfg.height / r.height;
          return [Math.min(Math.max(x, CURSOR_BOX[0]), CURSOR_BOX[1]), Math.min(Math.max(y, CURSOR_BOX[2]), CURSOR_BOX[3])];
        };
        const onDown = (ev) => { cursor = toWorld(ev); button = true; canvas.setPointerCapture(ev.pointerId); ev.preventDefault(); };
        const onMove = (ev) => { cursor = toWorld(ev); };
        const onUp = (ev) => { cursor = toWorld(ev); button = false; };
        canvas.addEventListener("pointerdown", onDown);
        canvas.addEventListener("pointermove", onMove);
        canvas.addEventListener("pointerup", onUp);
        canvas.addEventListener("pointercancel", onUp);
        const flush = (all) => {
          while (trial.on_chunk && (rows.length - sent >= trial.chunk_frames || (all && rows.length > sent))) {
            const start = sent, frames = rows.slice(start, start + trial.chunk_frames), mySeq = seq++;
            sent += frames.length;
            chain = chain.then(() => retrying(() => trial.on_chunk({ seq: mySeq, start, frames }, trialId)))
              .catch((e) => { uploadError = uploadError || e; });
          }
        };
        let t0 = null, last = null, acc = 0;
        const dtMs = cfg.dt * 1000;
        const lab = { phase: "passive", get pos() { return s.pos; }, get held() { return held; }, get step() { return n; }, canvas };
        window.physimLab = lab;
        const tick = (ts) => {
          if (t0 === null) { t0 = ts; last = ts; acc = dtMs; }
          frameMs.push(ts - last);
          acc += ts - last; last = ts;
          let k = 0;
          while (acc >= dtMs && n < total && k < trial.max_steps_per_frame) {
            const interactive = n >= spec.passive_frames;
            held = interactive ? P.grab(cfg, held, button, s.pos, cursor) : 0;
            rows.push(row(performance.now() - t0 - 0, cursor, button, held, s));
            s = P.step(cfg, s, spec.masses, spec.forces, held, cursor);
            n++; k++; acc -= dtMs;
          }
          if (k === trial.max_steps_per_frame) acc = 0; // fell behind: do not catch up in a burst
          stepsHist[k] = (stepsHist[k] || 0) + 1;
          lab.phase = n < spec.passive_frames ? "passive" : "interactive";
          status.textContent = n < spec.passive_frames ? "Watch"
            : held > 0 ? `Holding ${spec.question === "ab" ? (["A", "B"][held - 1] || "a grey puck") : "puck " + held}`
              : "Grab a puck: hold the button down over it";
          bar.style.width = `${(100 * n) / total}%`;
          draw(ctx, cfg, scale, s, cursor, held, spec, lab.phase);
          if (n >= total) {
            held = 0;
            rows.push(row(performance.now() - t0, cursor, button, 0, s));
            flush(true);
            canvas.removeEventListener("pointerdown", onDown);
            canvas.removeEventListener("pointermove", onMove);
            canvas.removeEventListener("pointerup", onUp);
            lab.phase = "judgment";
            draw(ctx, cfg, scale, s, cursor, 0, spec, "done");
            status.textContent = "Time is up";
            // the server lost this attempt (it restarted mid-trial): end the trial with
            // data.restart, and the next load_trial starts the same plan slot again
            const lost = (e) => e && e.status === 409 && /incomplete/.test(e.message || "");
            const restart = async (box) => {
              box.innerHTML = "<p>The connection to the study was interrupted: this trial starts again.</p>";
              await new Promise((r) => setTimeout(r, 2000));
              lab.phase = "restart";
              resolve({ done: false, restart: true, trial_id: trialId });
            };
            this.judge(el.querySelector("#pw-judge"), spec, async (answer, confidence, rtMs) => {
              await chain;
              if (lost(uploadError)) return restart(el.querySelector("#pw-judge"));
              if (uploadError) throw uploadError;
              const result = {
                done: false, trial_id: trialId, frames: rows, answer, confidence, rt_judgment_ms: rtMs,
                frame_ms: frameMs.slice(1), steps_per_frame: stepsHist,
                screen: { width: screen.width, height: screen.height, dpr },
              };
              try {
                if (trial.on_commit) await retrying(() => trial.on_commit(result, trialId));
              } catch (e) {
                if (lost(e)) return restart(el.querySelector("#pw-judge"));
                throw e;
              }
              lab.phase = "committed";
              resolve(result);
            });
            return;
          }
          flush(false);
          requestAnimationFrame(tick);
        };
        requestAnimationFrame(tick);
      });
    }

    judge(box, spec, submit) {
      const t0 = performance.now();
      let html = "";
      const radios = (name, opts) => opts.map((o) => `<label class="pw-opt"><input type="radio" name="${name}" value="${o}"> ${o}</label>`).join(" ");
      if (spec.question === "ab") {
        const q = spec.task === "mass" ? "Is A or B heavier?" : "What is the relationship between A and B?";
        html = `<p class="pw-q">${q}</p><div>${radios("choice", spec.choices)}</div>`;
      } else if (spec.task === "mass") {
        const opts = spec.world === "bramley2018" ? ["1", "2"] : ["1", "2", "3"];
        html = `<p class="pw-q">How heavy is each puck?</p>` + [0, 1, 2, 3].map((k) => `<div>Puck ${k + 1}: ${radios("m" + k, opts)}</div>`).join("");
      } else {
        html = `<p class="pw-q">What does each pair do?</p>` + PAIR_NAMES.map((p, c) => `<div>Pucks ${p}: ${radios("f" + c, ["attract", "none", "repel"])}</div>`).join("");
      }
      html += `<p>How confident are you? <input type="range" id="pw-conf" min="0" max="100" value="50"> <span id="pw-conf-v">50</span></p>
        <button id="pw-submit" class="jspsych-btn" disabled>Submit</button> <span id="pw-msg"></span>`;
      box.innerHTML = html;
      const conf = box.querySelector("#pw-conf"), btn = box.querySelector("#pw-submit"), msg = box.querySelector("#pw-msg");
      conf.addEventListener("input", () => { box.querySelector("#pw-conf-v").textContent = conf.value; });
      const value = (name) => { const c = box.querySelector(`input[name="${name}"]:checked`); return c ? c.value : null; };
      const answer = () => {
        if (spec.question === "ab") { const v = value("choice"); return v === null ? null : { choice: v }; }
        if (spec.task === "mass") { const m = [0, 1, 2, 3].map((k) => value("m" + k)); return m.includes(null) ? null : { masses: m.map(Number) }; }
        const f = PAIR_NAMES.map((_, c) => value("f" + c)); return f.includes(null) ? null : { forces: f };
      };
      box.addEventListener("change", () => { btn.disabled = answer() === null; });
      btn.addEventListener("click", async () => {
        btn.disabled = true; msg.textContent = "Saving...";
        try { await submit(answer(), Number(conf.value), performance.now() - t0); }
        catch (e) { msg.textContent = `Could not save (${e.message || e}); press Submit to try again.`; btn.disabled = false; }
      });
    }
  }
  PuckWorldPlugin.info = info;
  return PuckWorldPlugin;
})(jsPsychModule);
