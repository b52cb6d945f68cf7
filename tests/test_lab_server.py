"""The study server's protocol, in process (FastAPI's TestClient on a real SQLite file): a trial
from join to commit, read back as a GameLog; tokens; resume; the refusals of bad uploads."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from fastapi.testclient import TestClient

from experiments.lab import games, read_games
from experiments.lab.app import create_app
from experiments.lab.store import N_COLUMNS
from experiments.lab.study import STUDIES, StudyError, load_study, parse_study, plan

RT = "researcher-secret"
SHORT = dict(name="t", world="paper", question="each", conditions={"split": "test"},
             blocks=[{"task": "mass", "practice": 0, "trials": 1},
                     {"task": "force", "practice": 0, "trials": 1}],
             passive_frames=5, trial_frames=30)


@pytest.fixture
def lab(tmp_path):
    app = create_app(tmp_path / "lab.sqlite", parse_study(SHORT), RT)
    with TestClient(app) as client:
        yield client, app.state.store, tmp_path / "lab.sqlite"


def join(client, **recruitment):
    r = client.post("/api/participants", json={"browser": {"userAgent": "pytest"},
                                               "recruitment": recruitment})
    assert r.status_code == 200, r.text
    return {"Authorization": f"Bearer {r.json()['token']}"}, r.json()["participant"]


def rows_for(spec, n, start=0):
    """n valid rows from frame ``start``: the start state, the cursor on puck 1, held 1."""
    out = []
    for i in range(start, start + n):
        r = [i * 1000 / 60, 1.0, 1.0, 1.0, 1.0] + list(np.ravel(spec["pos"])) + [0.0] * 8
        out.append(r)
    return out


def answer_for(spec):
    if spec["task"] == "mass":
        return {"masses": [1, 2, 3, 1]}
    return {"forces": ["attract", "none", "repel", "none", "none", "none"]}


def play(client, auth, chunk=16):
    """Fetch the next trial, upload all its frames, commit; returns the trial."""
    tr = client.get("/api/next", headers=auth).json()["trial"]
    n = tr["spec"]["passive_frames"] + tr["spec"]["trial_frames"] + 1
    for seq, start in enumerate(range(0, n, chunk)):
        r = client.post(f"/api/trials/{tr['id']}/frames", headers=auth,
                        json={"seq": seq, "start": start,
                              "frames": rows_for(tr["spec"], min(chunk, n - start), start)})
        assert r.status_code == 200, r.text
    r = client.post(f"/api/trials/{tr['id']}/commit", headers=auth,
                    json={"n_frames": n, "answer": answer_for(tr["spec"]), "confidence": 70,
                          "client": {"frame_ms": [16.7, 16.6, 33.4]}})
    assert r.status_code == 200, r.text
    return tr


def test_a_trial_is_stored_and_read_back_as_a_gamelog(lab):
    client, store, db = lab
    auth, pid = join(client, PROLIFIC_PID="prolific-123", STUDY_ID="s-9", SESSION_ID="x")
    tr = play(client, auth)
    logs = read_games(db)
    assert len(logs) == 1
    g = logs[0]
    assert g.n_frames == 36 and g.player == pid and pid.startswith("p-")
    assert g.held.dtype == np.int8 and set(g.held.tolist()) == {1}
    np.testing.assert_allclose(g.pos[0], tr["spec"]["pos"], rtol=1e-6)
    np.testing.assert_allclose(g.masses, tr["spec"]["masses"])
    assert g.task == tr["spec"]["task"] and g.world == "paper"
    task = tr["spec"]["task"]
    assert g.meta["answer"] == answer_for(tr["spec"]) and g.meta["confidence"] == {task: 70}
    # the scorer's terms: the masses, or each pair's strength (+3 attract, -3 repel)
    assert g.meta["answers"] == {task: [1.0, 2.0, 3.0, 1.0] if task == "mass"
                                 else [3.0, 0.0, -3.0, 0.0, 0.0, 0.0]}
    assert g.meta["game"] == f"lab:{tr['id']}"
    assert g.meta["complete"] is True and g.meta["study"] == "t"
    assert g.meta["trial_index"] == 0 and g.meta["browser"]["userAgent"] == "pytest"
    # the recruiting site's IDs are kept apart: in recruitment.csv only
    h = {"Authorization": f"Bearer {RT}"}
    exported = client.get("/api/admin/trials.csv", headers=h).text + \
        client.get("/api/admin/export.jsonl", headers=h).text + \
        client.get("/api/admin/frames.csv", headers=h).text
    assert pid in exported and "prolific-123" not in exported and "s-9" not in exported
    assert "prolific-123" in client.get("/api/admin/recruitment.csv", headers=h).text
    trials = client.get("/api/admin/trials.csv", headers=h).text.splitlines()
    assert trials[0].split(",") == games.TRIAL_COLUMNS and len(trials) == 2


def test_participants_are_isolated_and_admin_needs_the_researcher_token(lab):
    client, store, _ = lab
    a, _ = join(client)
    b, _ = join(client)
    tr = client.get("/api/next", headers=a).json()["trial"]
    body = {"seq": 0, "start": 0, "frames": rows_for(tr["spec"], 3)}
    r = client.post(f"/api/trials/{tr['id']}/frames", headers=b, json=body)
    assert r.status_code == 404 and "for this participant" in r.json()["detail"]
    assert client.get("/api/admin/export.jsonl", headers=a).status_code == 403
    assert client.get("/api/admin/status").status_code == 401
    assert client.get("/api/next", headers={"Authorization": "Bearer forged"}).status_code == 401
    assert store.counts()["frames"] == 0


def test_a_reload_mid_trial_restarts_that_trial_and_keeps_the_partial_one(lab):
    client, store, db = lab
    auth, _ = join(client)
    first = client.get("/api/next", headers=auth).json()["trial"]
    # asking again before any frame: the same attempt
    assert client.get("/api/next", headers=auth).json()["trial"]["id"] == first["id"]
    r = client.post(f"/api/trials/{first['id']}/frames", headers=auth,
                    json={"seq": 0, "start": 0, "frames": rows_for(first["spec"], 10)})
    assert r.status_code == 200
    again = client.get("/api/next", headers=auth).json()["trial"]
    assert again["index"] == first["index"] and again["id"] != first["id"]
    statuses = {t["id"]: t["status"] for t in store.trials()}
    assert statuses == {first["id"]: "incomplete", again["id"]: "open"}
    r = client.post(f"/api/trials/{first['id']}/frames", headers=auth,
                    json={"seq": 1, "start": 10, "frames": rows_for(first["spec"], 5, 10)})
    assert r.status_code == 409 and "incomplete" in r.json()["detail"]
    assert read_games(db) == []
    partial = read_games(db, include_incomplete=True)
    assert len(partial) == 1 and partial[0].n_frames == 10 and not partial[0].meta["complete"]
    play(client, auth)
    play(client, auth)
    assert client.get("/api/next", headers=auth).json()["done"] is True
    assert len(read_games(db)) == 2


def test_plans_follow_the_seed():
    study = load_study()
    a, b, c = plan(study, 1), plan(study, 1), plan(study, 2)
    assert a == b and a != c
    assert len(a) == study.n_trials == 12
    blocks = [t["task"] for t in a]
    assert blocks[0] == blocks[5] and blocks[6] == blocks[11] and blocks[0] != blocks[6]
    assert [t["practice"] for t in a[:6]] == [True] + [False] * 5
    tests = [t["condition"] for t in a if not t["practice"] and t["task"] == "mass"]
    assert len(set(tests)) == 5 and all(0 <= i < 20 for i in tests)  # test split, no repeat


def test_the_bramley2018_study_follows_their_design():
    study = load_study(STUDIES / "bramley2018.json")
    assert study.world_config.force_scale == pytest.approx(math.pi * 0.25**2)
    assert study.n_frames == 1801 and study.passive_frames == 0
    trials = plan(study, 3)
    assert [t["task"] for t in trials].count("mass") == 10
    sources = {t["source"].split(":")[0] for t in trials}
    assert len(sources) == 1 and sources <= {f"P{i}" for i in range(31, 41)}  # yoked, test split
    test_worlds = sorted(int(t["world_id"]) for t in trials if t["task"] == "force"
                         and not t["practice"])
    assert test_worlds == list(range(1, 10))
    for t in trials:
        f = np.asarray(t["forces"])
        assert set(np.unique(f)) <= {-3.0, 0.0, 3.0} and np.all(f == f.T)
        assert t["masses"][2:] == [1.0, 1.0] and set(t["masses"][:2]) <= {1.0, 2.0}
        assert t["choices"] == (["A", "same", "B"] if t["task"] == "mass"
                                else ["attract", "none", "repel"])


@pytest.mark.parametrize("change, message", [
    (dict(blocks=[]), "blocks"),
    (dict(world="moon"), "world"),
    (dict(colour="red"), "unknown keys"),
    (dict(trial_frames=5), "trial_frames"),
    (dict(conditions={"split": "test", "indices": [99]}), "indices"),
    (dict(blocks=[{"task": "mass", "trials": 25}]), "hold fewer"),
    (dict(conditions={"csv": "no/such.csv"}), "no such file"),
])
def test_bad_study_files_are_refused_with_the_reason(change, message):
    with pytest.raises(StudyError, match=message):
        parse_study({**SHORT, **change})


# --- bad input: each refused with a 4xx and one message, nothing stored changes -------------

def _snapshot(store):
    return (games.export_jsonl(store), store.counts(),
            [(t["id"], t["status"], t["n_frames"], t["n_chunks"]) for t in store.trials()])


def _bad_cases():
    def frames(mutate, seq=1, start=12):
        def body(spec):
            rows = rows_for(spec, 4, start)
            mutate(rows)
            return json.dumps({"seq": seq, "start": start, "frames": rows})
        return body

    def commit(d):
        return lambda spec: json.dumps(dict({"n_frames": 36, "answer": answer_for(spec),
                                             "confidence": 50}, **d))

    def set_(i, j, v):
        def f(rows):
            rows[i][j] = v
        return f

    return [
        ("not json", "frames", lambda spec: "{seq: 1", 400, "not valid JSON"),
        ("a list", "frames", lambda spec: "[1, 2]", 400, "JSON object"),
        ("NaN literal", "frames", lambda spec: frames(lambda r: None)(spec).replace(
            '"frames": [[', '"frames": [[NaN, ', 1).replace(", 0.0]]", "]]", 1), 400, "NaN"),
        ("null (a JS NaN)", "frames", frames(set_(0, 7, None)), 400, "not a number"),
        ("short row", "frames", frames(lambda r: r[1].pop()), 400, "21 numbers"),
        ("held 7", "frames", frames(set_(2, 4, 7)), 400, "held"),
        ("button 0.5", "frames", frames(set_(0, 3, 0.5)), 400, "button"),
        ("time goes back", "frames", frames(set_(3, 0, 0.0)), 400, "time_ms"),
        ("puck outside", "frames", frames(set_(1, 5, 40.0)), 400, "outside the arena"),
        ("huge velocity", "frames", frames(set_(1, 15, 1e9)), 400, "velocity"),
        ("seq skips", "frames", frames(lambda r: None, seq=3), 409, "out of order"),
        ("start gap", "frames", frames(lambda r: None, start=20), 409, "out of order"),
        ("seq replayed", "frames", frames(lambda r: None, seq=0, start=0), 409, "out of order"),
        ("time before stored", "frames", frames(set_(0, 0, 0.0)), 409, "precedes"),
        ("too many rows", "frames", lambda spec: json.dumps(
            {"seq": 1, "start": 12, "frames": rows_for(spec, 601, 12)}), 413, "at most 600"),
        ("oversized body", "frames", lambda spec: json.dumps(
            {"seq": 1, "start": 12, "frames": [], "pad": "x" * (1 << 20)}), 413, "too large"),
        ("commit early", "commit", commit({}), 409, "holds 12 frames"),
        ("bad answer", "commit", commit({"answer": {"masses": [1, 2]}}), 400, "answer"),
        ("confidence 150", "commit", commit({"confidence": 150}), 400, "confidence"),
        ("confidence NaN", "commit", lambda spec: commit({})(spec).replace(
            '"confidence": 50', '"confidence": NaN'), 400, "NaN"),
    ]


BAD = _bad_cases()


@pytest.mark.parametrize("case", BAD, ids=[c[0] for c in BAD])
def test_bad_uploads_are_refused_and_change_nothing(lab, case):
    name, route, body, status, words = case
    client, store, _ = lab
    auth, _ = join(client)
    tr = client.get("/api/next", headers=auth).json()["trial"]
    ok = client.post(f"/api/trials/{tr['id']}/frames", headers=auth,
                     json={"seq": 0, "start": 0, "frames": rows_for(tr["spec"], 12)})
    assert ok.status_code == 200
    before = _snapshot(store)
    r = client.post(f"/api/trials/{tr['id']}/{route}", headers=dict(auth, **{
        "Content-Type": "application/json"}), content=body(tr["spec"]))
    assert r.status_code == status, r.text
    detail = r.json()["detail"]
    assert isinstance(detail, str) and words in detail
    assert _snapshot(store) == before


def test_other_refusals_have_one_message(lab):
    client, store, _ = lab
    before = _snapshot(store)
    cases = [
        client.post("/api/participants", json={"recruitment": {"EMAIL": "a@b"}}),
        client.post("/api/participants", json={"recruitment": {"PROLIFIC_PID": "x" * 600}}),
        client.get("/api/next"),
        client.post("/api/trials/1/commit", headers={"Authorization": "Bearer nobody"},
                    json={}),
    ]
    assert [r.status_code for r in cases] == [400, 400, 401, 401]
    assert all(isinstance(r.json()["detail"], str) for r in cases)
    assert _snapshot(store) == before
    auth, _ = join(client)
    tr = client.get("/api/next", headers=auth).json()["trial"]
    rows = rows_for(tr["spec"], 5)
    # frame 0 must be the trial's start state: puck 1 moved 0.1 m towards the middle, so the
    # row stays inside the arena whatever trial the participant drew
    rows[0][5] += 0.1 if rows[0][5] < 3.0 else -0.1
    r = client.post(f"/api/trials/{tr['id']}/frames", headers=auth,
                    json={"seq": 0, "start": 0, "frames": rows})
    assert r.status_code == 400 and "start state" in r.json()["detail"]
    assert N_COLUMNS == 21


def test_the_command_line_refuses_a_bad_study_and_exports_a_database(lab, tmp_path, capsys):
    from experiments.lab.__main__ import main
    with pytest.raises(SystemExit) as e:
        main(["--db", str(tmp_path / "x.sqlite"), "--study", str(tmp_path / "none.json")])
    assert e.value.code == 2 and "no such file" in capsys.readouterr().err
    client, store, db = lab
    auth, pid = join(client)
    play(client, auth)
    main(["export", "--db", str(db), "--out", str(tmp_path / "out")])
    trials = (tmp_path / "out" / "trials.csv").read_text().splitlines()
    frames = (tmp_path / "out" / "frames.csv").read_text().splitlines()
    assert len(trials) == 2 and pid in trials[1] and len(frames) == 1 + 36
    with pytest.raises(SystemExit):
        main(["export", "--db", str(tmp_path / "missing.sqlite"), "--out", str(tmp_path)])


def test_progress_and_one_trial_for_the_researcher(lab):
    client, store, _ = lab
    auth, pid = join(client)
    assert client.get("/api/me", headers=auth).json() == {"participant": pid, "done": 0,
                                                          "n_trials": 2}
    tr = play(client, auth)
    assert client.get("/api/me", headers=auth).json()["done"] == 1
    h = {"Authorization": f"Bearer {RT}"}
    one = client.get(f"/api/admin/trials/{tr['id']}", headers=h).json()
    assert one["status"] == "complete" and len(one["frames"]) == 36 and one["participant"] == pid
    assert client.get("/api/admin/trials/999", headers=h).status_code == 404
    r = client.get(f"/api/admin/trials/{tr['id']}/scores", headers=h)
    assert r.status_code == 404 and "score_humans" in r.json()["detail"]


def test_the_replay_hook_serves_the_scorers_rows_of_one_trial(tmp_path):
    scores = tmp_path / "scores"
    scores.mkdir()
    (scores / "windows.csv").write_text("game,frame,mass_entropy\nlab:1,0,5.0\nlab:1,10,4.5\n"
                                        "lab:2,0,5.0\n")
    app = create_app(tmp_path / "lab.sqlite", parse_study(SHORT), RT, scores_dir=scores)
    with TestClient(app) as client:
        h = {"Authorization": f"Bearer {RT}"}
        rows = client.get("/api/admin/trials/1/scores", headers=h).json()["rows"]
        assert [r["frame"] for r in rows] == ["0", "10"] and rows[1]["mass_entropy"] == "4.5"
        r = client.get("/api/admin/trials/3/scores", headers=h)
        assert r.status_code == 404 and "no rows of trial 3" in r.json()["detail"]
        assert client.get("/api/admin/trials/1/scores").status_code == 401
