"""The study server's HTTP routes (FastAPI): the page, the participant protocol, the researcher's.

Participant protocol (JSON bodies; ``Authorization: Bearer <token>`` after the first call):

  GET  /api/study                     the study's public settings and the world's constants
  POST /api/participants              {browser, recruitment} -> {token, participant, n_trials}
  GET  /api/me                        {participant, done, n_trials}
  GET  /api/next                      {done: false, trial: {id, index, n_trials, spec}} or
                                      {done: true, completion_url}
  POST /api/trials/{id}/frames        {seq, start, frames: [[21 numbers], ...]} -> {stored}
  POST /api/trials/{id}/commit        {n_frames, answer, confidence, client} -> {ok}

Researcher routes (``Authorization: Bearer <researcher token>``, given at start):

  GET /api/admin/status               counts of participants, trials by status, frames
  GET /api/admin/trials.csv           one row per committed trial (games.TRIAL_COLUMNS)
  GET /api/admin/frames.csv           every committed frame (?trial=ID for one trial)
  GET /api/admin/export.jsonl         committed trials with their frames, one per line
  GET /api/admin/recruitment.csv      pid -> PROLIFIC_PID, STUDY_ID, SESSION_ID
  GET /api/admin/trials/{id}          one trial (any status) with its spec and frames
  GET /api/admin/trials/{id}/scores   the scorer's windows.csv rows of game "lab:<id>" (404
                                      until ``--scores DIR`` points at score_humans output)

Every refusal is a 4xx whose JSON is ``{"detail": "<one message>"}``, and a refused request
changes nothing that is stored.
"""

from __future__ import annotations

import csv
import hmac
import json
import math
import secrets
import time
from pathlib import Path
from typing import Optional

import numpy as np
from fastapi import FastAPI, HTTPException, Request
from fastapi.responses import FileResponse, JSONResponse, PlainTextResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from starlette.concurrency import run_in_threadpool

from experiments.lab import games
from experiments.lab.store import N_COLUMNS, Conflict, NotFound, Store
from experiments.lab.study import Study, plan

WEB = Path(__file__).resolve().parents[2] / "lab"
MAX_BODY = 1 << 20          # bytes of one request body
MAX_CHUNK_ROWS = 600        # frames of one chunk (10 s)
MAX_TEXT = 500              # characters of one browser or recruitment string
RECRUITMENT_KEYS = ("PROLIFIC_PID", "STUDY_ID", "SESSION_ID")
FORCE_WORDS = ("attract", "none", "repel")


def bad(msg: str, code: int = 400):
    raise HTTPException(status_code=code, detail=msg)


async def _json(request: Request) -> dict:
    """The request's JSON object, or a 4xx with the reason."""
    length = request.headers.get("content-length")
    if length is not None and (not length.isdigit() or int(length) > MAX_BODY):
        bad(f"request body too large: at most {MAX_BODY} bytes", 413)
    body = await request.body()
    if len(body) > MAX_BODY:
        bad(f"request body too large: at most {MAX_BODY} bytes", 413)
    try:
        d = json.loads(body, parse_constant=lambda c: bad(f"{c} is not allowed in the body"))
    except (json.JSONDecodeError, UnicodeDecodeError):
        bad("the body is not valid JSON")
    if not isinstance(d, dict):
        bad("the body must be a JSON object")
    return d


def _int_field(d: dict, key: str, low: int = 0) -> int:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        bad(f"{key} must be an integer >= {low}")
    return v


def check_rows(frames, cfg: dict) -> np.ndarray:
    """A chunk's frames as float64 [n, 21], or a 400 naming the first bad value."""
    if not isinstance(frames, list) or not frames:
        bad("frames must be a non-empty list of rows")
    if len(frames) > MAX_CHUNK_ROWS:
        bad(f"too many frames in one chunk: at most {MAX_CHUNK_ROWS}", 413)
    for i, r in enumerate(frames):
        if not isinstance(r, list) or len(r) != N_COLUMNS:
            bad(f"frames[{i}] must be a list of {N_COLUMNS} numbers")
        for v in r:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                bad(f"frames[{i}] holds a value that is not a number")
    a = np.asarray(frames, np.float64)
    if not np.all(np.isfinite(a)):
        bad("frames hold NaN or infinite values")
    held, button = a[:, 4], a[:, 3]
    if np.any((held != np.round(held)) | (held < 0) | (held > 4)):
        bad("held must be 0 (none) or a puck 1..4")
    if np.any((button != 0) & (button != 1)):
        bad("button must be 0 or 1")
    if np.any(np.diff(a[:, 0]) < 0) or np.any(a[:, 0] < 0):
        bad("time_ms must be >= 0 and must not decrease")
    w, h = cfg["width"], cfg["height"]
    pos = a[:, 5:13].reshape(-1, 4, 2)
    if np.any(pos[..., 0] < 0) or np.any(pos[..., 0] > w) or np.any(pos[..., 1] < 0) \
            or np.any(pos[..., 1] > h):
        bad("a puck position lies outside the arena")
    cur = a[:, 1:3]
    if np.any(cur[:, 0] < 0) or np.any(cur[:, 0] > w) or np.any(cur[:, 1] < 0) \
            or np.any(cur[:, 1] > h):
        bad("the cursor lies outside the arena")
    if np.any(np.abs(a[:, 13:21]) > 1000):
        bad("a puck velocity is beyond 1000 m/s")
    return a


def check_answer(spec: dict, d: dict) -> tuple[dict, float]:
    answer, conf = d.get("answer"), d.get("confidence")
    if isinstance(conf, bool) or not isinstance(conf, (int, float)) or not math.isfinite(conf) \
            or not 0 <= conf <= 100:
        bad("confidence must be a number in 0..100")
    if not isinstance(answer, dict):
        bad("answer must be a JSON object")
    if spec["question"] == "ab":
        if set(answer) != {"choice"} or answer["choice"] not in spec["choices"]:
            bad(f"answer must be {{'choice': one of {spec['choices']}}}")
    elif spec["task"] == "mass":
        m = answer.get("masses")
        allowed = (1, 2) if spec["world"] == "bramley2018" else (1, 2, 3)
        if set(answer) != {"masses"} or not isinstance(m, list) or len(m) != 4 \
                or any(isinstance(x, bool) or x not in allowed for x in m):
            bad(f"answer must be {{'masses': 4 values in {list(allowed)}}}")
    else:
        f = answer.get("forces")
        if set(answer) != {"forces"} or not isinstance(f, list) or len(f) != 6 \
                or any(x not in FORCE_WORDS for x in f):
            bad(f"answer must be {{'forces': 6 of {list(FORCE_WORDS)}}} (pairs 12 13 14 23 24 34)")
    return answer, float(conf)


def _small_json(v, key: str, limit: int = 200_000):
    if not isinstance(v, dict):
        bad(f"{key} must be a JSON object")
    if len(json.dumps(v)) > limit:
        bad(f"{key} is too large: at most {limit} characters", 413)
    return v


def create_app(db_path, study: Study, researcher_token: Optional[str] = None,
               scores_dir: Optional[Path] = None, sync: str = "normal") -> FastAPI:
    """The app for one study on one database. researcher_token: None draws one
    (``app.state.researcher_token``); sync: the store's durability (``store.Store``).
    Every response carries ``Server-Timing: app;dur=<ms>``, the server's own time on it."""
    store = Store(db_path, sync)
    store.put_study(study.name, study.public())
    token = researcher_token or secrets.token_urlsafe(24)
    app = FastAPI(title=f"physim lab: {study.name}", docs_url=None, redoc_url=None)
    app.state.store, app.state.study, app.state.researcher_token = store, study, token
    public = study.public()
    cfg = public["world_config"]

    @app.middleware("http")
    async def timing(request: Request, call_next):
        t0 = time.perf_counter()
        response = await call_next(request)
        response.headers["Server-Timing"] = f"app;dur={(time.perf_counter() - t0) * 1000:.2f}"
        return response

    @app.exception_handler(NotFound)
    async def _nf(request, exc):
        return JSONResponse({"detail": str(exc)}, status_code=404)

    @app.exception_handler(Conflict)
    async def _cf(request, exc):
        return JSONResponse({"detail": str(exc)}, status_code=409)

    def bearer(request: Request) -> str:
        auth = request.headers.get("authorization", "")
        if not auth.startswith("Bearer ") or len(auth) > 300:
            bad("missing bearer token (Authorization: Bearer <token>)", 401)
        return auth[7:]

    def participant(request: Request):
        try:
            return store.participant(bearer(request))
        except NotFound:
            bad("unknown participant token", 401)

    def researcher(request: Request) -> None:
        if not hmac.compare_digest(bearer(request), token):
            bad("this route needs the researcher token", 403)

    # --- the page ----------------------------------------------------------------------

    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(WEB / "index.html")

    @app.get("/replay", include_in_schema=False)
    def replay():
        return FileResponse(WEB / "replay.html")

    app.mount("/static", StaticFiles(directory=WEB / "src"), name="static")
    vendor = WEB / "node_modules"
    if vendor.exists():
        app.mount("/vendor", StaticFiles(directory=vendor), name="vendor")

    # --- participants --------------------------------------------------------------------

    @app.get("/api/study")
    def get_study():
        return public

    @app.post("/api/participants")
    async def new_participant(request: Request):
        d = await _json(request)
        return await run_in_threadpool(_new_participant, d)

    def _new_participant(d: dict):
        browser = _small_json(d.get("browser", {}), "browser", 5000)
        rec = d.get("recruitment", {})
        if not isinstance(rec, dict) or set(rec) - set(RECRUITMENT_KEYS):
            bad(f"recruitment may hold only {list(RECRUITMENT_KEYS)}")
        for k, v in rec.items():
            if not isinstance(v, str) or len(v) > MAX_TEXT:
                bad(f"recruitment.{k} must be a string of at most {MAX_TEXT} characters")
        seed = secrets.randbits(63)
        tok, pid = store.add_participant(study.name, seed, plan(study, seed), browser, rec)
        return {"token": tok, "participant": pid, "n_trials": study.n_trials}

    @app.get("/api/me")
    def me(request: Request):
        p = participant(request)
        return {"participant": p["pid"], "done": store.n_complete(p["id"]),
                "n_trials": study.n_trials}

    @app.get("/api/next")
    def next_trial(request: Request):
        p = participant(request)
        nxt = store.next_trial(p["id"])
        if nxt is None:
            return {"done": True, "completion_url": study.completion_url}
        tid, spec, idx, total = nxt
        return {"done": False, "trial": {"id": tid, "index": idx, "n_trials": total,
                                         "spec": spec}}

    # the async routes read the body on the event loop, then do the checks and the SQLite
    # transaction (which waits for the disk) on a worker thread
    @app.post("/api/trials/{trial_id}/frames")
    async def frames(trial_id: int, request: Request):
        d = await _json(request)
        return await run_in_threadpool(_frames, trial_id, request, d)

    def _frames(trial_id: int, request: Request, d: dict):
        p = participant(request)
        seq, start = _int_field(d, "seq"), _int_field(d, "start")
        rows = check_rows(d.get("frames"), cfg)
        spec = store.trial_spec(p["id"], trial_id)
        if start == 0 and not np.allclose(rows[0, 5:13], np.ravel(spec["pos"]), atol=1e-6):
            bad("frame 0 is not this trial's start state")
        n = store.add_chunk(p["id"], trial_id, seq, start, rows, study.n_frames)
        return {"stored": n}

    @app.post("/api/trials/{trial_id}/commit")
    async def commit(trial_id: int, request: Request):
        d = await _json(request)
        return await run_in_threadpool(_commit, trial_id, request, d)

    def _commit(trial_id: int, request: Request, d: dict):
        p = participant(request)
        n = _int_field(d, "n_frames", 1)
        spec = store.trial_spec(p["id"], trial_id)
        answer, conf = check_answer(spec, d)
        client = _small_json(d.get("client", {}), "client")
        store.commit(p["id"], trial_id, n, answer, conf, client, study.n_frames)
        return {"ok": True}

    # --- researcher ----------------------------------------------------------------------

    @app.get("/api/admin/status")
    def status(request: Request):
        researcher(request)
        return dict(store.counts(), study=study.name)

    @app.get("/api/admin/trials.csv")
    def trials_csv(request: Request):
        researcher(request)
        return PlainTextResponse(games.trials_csv(store), media_type="text/csv")

    @app.get("/api/admin/frames.csv")
    def frames_csv(request: Request, trial: Optional[int] = None):
        researcher(request)
        ids = None if trial is None else [trial]
        return PlainTextResponse(games.frames_csv(store, ids), media_type="text/csv")

    @app.get("/api/admin/export.jsonl")
    def export(request: Request):
        researcher(request)
        return PlainTextResponse(games.export_jsonl(store), media_type="application/x-ndjson")

    @app.get("/api/admin/recruitment.csv")
    def recruitment(request: Request):
        researcher(request)
        rows = store.recruitment()
        out = "pid,prolific_pid,study_id,session_id\n" + "".join(
            ",".join(str(r[k] or "") for k in ("pid", "prolific_pid", "study_id", "session_id"))
            + "\n" for r in rows)
        return PlainTextResponse(out, media_type="text/csv")

    @app.get("/api/admin/trials/{trial_id}")
    def one_trial(trial_id: int, request: Request):
        researcher(request)
        t = store.trial(trial_id)
        if t is None:
            bad(f"no trial {trial_id}", 404)
        fr = store.frames(trial_id)
        return {"id": trial_id, "participant": t["pid"], "status": t["status"],
                "spec": json.loads(t["spec"]),
                "answer": json.loads(t["answer"]) if t["answer"] else None,
                "confidence": t["confidence"], "frames": fr.tolist(), "world_config": cfg}

    @app.get("/api/admin/trials/{trial_id}/scores")
    def scores(trial_id: int, request: Request):
        researcher(request)
        path = None if scores_dir is None else Path(scores_dir) / "windows.csv"
        if path is None or not path.exists():
            bad("no observer scores: run python -m experiments.score_humans --db DB --out DIR "
                "and start the server with --scores DIR", 404)
        with open(path, newline="") as f:
            rows = [r for r in csv.DictReader(f) if r.get("game") == f"lab:{trial_id}"]
        if not rows:
            bad(f"the scores in {path} hold no rows of trial {trial_id}", 404)
        return {"rows": rows}

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon():
        return RedirectResponse("/static/favicon.svg")

    return app
