/* The default study: a jsPsych timeline of instructions, consent, the trials of the participant's
 * plan (practice first in each block; served one by one by /api/next) and a debrief, talking to
 * the study server (experiments/lab/app.py). The participant's token lives in localStorage, so a
 * reload resumes at the first trial not yet committed. PROLIFIC_PID, STUDY_ID and SESSION_ID
 * from the page's URL go to the server once, at consent. */
(async function () {
  "use strict";
  const api = async (method, path, body, token) => {
    const headers = { "Content-Type": "application/json" };
    if (token) headers.Authorization = `Bearer ${token}`;
    const r = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
    const out = await r.json().catch(() => ({}));
    if (!r.ok) {
      const e = new Error(out.detail || `HTTP ${r.status}`);
      e.status = r.status;
      e.fatal = r.status >= 400 && r.status < 500; // retrying a refusal cannot help
      throw e;
    }
    return out;
  };
  const study = await api("GET", "/api/study");
  document.title = study.title;
  const key = `physim-lab:${study.name}`;
  let token = localStorage.getItem(key), resumed = false;
  if (token) {
    try { await api("GET", "/api/me", undefined, token); resumed = true; }
    catch (e) { localStorage.removeItem(key); token = null; }
  }
  const params = new URLSearchParams(location.search);
  const recruitment = {};
  for (const k of ["PROLIFIC_PID", "STUDY_ID", "SESSION_ID"]) if (params.get(k)) recruitment[k] = params.get(k);
  const browser = {
    userAgent: navigator.userAgent, language: navigator.language, platform: navigator.platform,
    screen: { width: screen.width, height: screen.height, dpr: window.devicePixelRatio || 1 },
    window: { width: innerWidth, height: innerHeight },
  };
  let declined = false, finished = false, completionUrl = study.completion_url;
  const jsPsych = initJsPsych({
    on_finish: () => {
      if (declined) { document.body.innerHTML = "<p>You chose not to take part. You may close this tab.</p>"; return; }
      if (completionUrl) location.href = completionUrl;
      else document.body.innerHTML = "<p>All done. You may close this tab.</p>";
    },
  });
  const ensureParticipant = async () => {
    if (!token) {
      const p = await api("POST", "/api/participants", { browser, recruitment });
      token = p.token;
      localStorage.setItem(key, token);
    }
    return token;
  };
  const timeline = [];
  if (!resumed) {
    if (study.instructions.length) {
      timeline.push({ type: jsPsychInstructions, pages: study.instructions, show_clickable_nav: true });
    }
    timeline.push({
      type: jsPsychHtmlButtonResponse,
      stimulus: study.consent || "<p>Do you agree to take part?</p>",
      choices: ["I agree", "I do not agree"],
      on_finish: (d) => { if (d.response !== 0) { declined = true; jsPsych.abortExperiment(); } },
    });
  }
  timeline.push({
    timeline: [{
      type: jsPsychPuckWorld,
      world_config: study.world_config,
      load_trial: async () => {
        await ensureParticipant();
        const next = await api("GET", "/api/next", undefined, token);
        if (next.done) { finished = true; if (next.completion_url) completionUrl = next.completion_url; return null; }
        return next.trial;
      },
      on_chunk: (chunk, id) => api("POST", `/api/trials/${id}/frames`, chunk, token),
      on_commit: (d, id) => api("POST", `/api/trials/${id}/commit`, {
        n_frames: d.frames.length, answer: d.answer, confidence: d.confidence,
        client: { frame_ms: d.frame_ms, steps_per_frame: d.steps_per_frame, screen: d.screen, rt_judgment_ms: d.rt_judgment_ms },
      }, token),
    }],
    loop_function: () => !finished,
  });
  timeline.push({
    type: jsPsychHtmlButtonResponse,
    stimulus: study.debrief || "<p>Thank you!</p>",
    choices: [completionUrl ? "Finish" : "Done"],
  });
  await jsPsych.run(timeline);
})();
