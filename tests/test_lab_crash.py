"""kill -9 of a running study server: committed trials survive byte for byte, the trial that
was being recorded becomes incomplete, and its participant resumes at that trial."""

from __future__ import annotations

import httpx
import numpy as np

from experiments.lab import read_games
from experiments.lab.browser import LabServer, study_file


def _rows(spec, n, start=0):
    return [[i * 1000 / 60, 1.0, 1.0, 0.0, 0.0] + list(np.ravel(spec["pos"])) + [0.0] * 8
            for i in range(start, start + n)]


def _play(client, auth, tr, upto=None):
    spec = tr["spec"]
    n = spec["passive_frames"] + spec["trial_frames"] + 1
    upto = n if upto is None else upto
    for seq, start in enumerate(range(0, upto, 20)):
        r = client.post(f"/api/trials/{tr['id']}/frames", headers=auth, json={
            "seq": seq, "start": start, "frames": _rows(spec, min(20, upto - start), start)})
        r.raise_for_status()
    if upto == n:
        client.post(f"/api/trials/{tr['id']}/commit", headers=auth, json={
            "n_frames": n, "answer": {"masses": [1, 1, 2, 3]}, "confidence": 40}).raise_for_status()


def test_kill_9_keeps_committed_trials_and_resumes(tmp_path):
    study = study_file(tmp_path / "study.json", blocks=[{"task": "mass", "practice": 0,
                                                         "trials": 3}],
                       passive_frames=5, trial_frames=50)
    db = tmp_path / "lab.sqlite"
    server = LabServer(db, study, log=tmp_path / "server.log").start()
    try:
        with httpx.Client(base_url=server.url, timeout=30) as c:
            people = []
            for _ in range(2):
                tok = c.post("/api/participants", json={}).json()["token"]
                people.append({"Authorization": f"Bearer {tok}"})
            for auth in people:
                _play(c, auth, c.get("/api/next", headers=auth).json()["trial"])
            cut = c.get("/api/next", headers=people[0]).json()["trial"]
            _play(c, people[0], cut, upto=40)  # mid-trial when the server dies
            before = server.admin("/api/admin/export.jsonl")
        server.stop(kill=True)
        server.start()
        with httpx.Client(base_url=server.url, timeout=30) as c:
            assert server.admin("/api/admin/export.jsonl") == before
            status = httpx.get(server.url + "/api/admin/status",
                               headers={"Authorization": f"Bearer {server.token}"}).json()
            assert status["complete"] == 2 and status["incomplete"] == 1
            resumed = c.get("/api/next", headers=people[0]).json()["trial"]
            assert resumed["index"] == cut["index"] == 1 and resumed["id"] != cut["id"]
            _play(c, people[0], resumed)
            assert c.get("/api/next", headers=people[0]).json()["trial"]["index"] == 2
    finally:
        server.stop()
    logs = read_games(db)
    assert [g.meta["trial_index"] for g in logs] == [0, 0, 1]
    partial = [g for g in read_games(db, include_incomplete=True) if not g.meta["complete"]]
    assert len(partial) == 1 and partial[0].n_frames == 40
