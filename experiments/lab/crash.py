"""kill -9 of the study server under load: ``python -m experiments.lab.crash [--participants 20]``.

Starts a server on a fresh database in OUT (default runs/lab_crash) with a study of 3 trials of
1,001 frames, sends ``--participants`` bots at it (``lab_bot --pace realtime``), and after
``--kill-after`` seconds takes the export (``/api/admin/export.jsonl``) and kills the server
with SIGKILL at once. It restarts the server on the same database and port and prints:

* whether the export after the restart is byte-identical to the one before the kill;
* the trials that were being recorded, now incomplete;
* whether the bots, which retry and play a lost trial again as the page does, went on to
  commit every trial of every participant.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from experiments.lab.browser import REPO, LabServer, study_file


def status(server: LabServer) -> dict:
    return json.loads(server.admin("/api/admin/status"))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--participants", type=int, default=20)
    ap.add_argument("--kill-after", type=float, default=25.0, help="seconds (default 25)")
    ap.add_argument("--out", default="runs/lab_crash")
    args = ap.parse_args(argv)
    if args.participants < 1 or args.kill_after <= 0:
        ap.error("--participants must be >= 1 and --kill-after > 0")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for p in out.glob("lab.sqlite*"):
        p.unlink()
    study = study_file(out / "study.json", name="crash",
                       blocks=[{"task": "mass", "practice": 0, "trials": 2},
                               {"task": "force", "practice": 0, "trials": 1}],
                       passive_frames=40, trial_frames=960)
    server = LabServer(out / "lab.sqlite", study, log=out / "server.log").start()
    bots = subprocess.Popen([sys.executable, "-m", "experiments.lab_bot", "--url", server.url,
                             "--participants", str(args.participants), "--pace", "realtime"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    try:
        time.sleep(args.kill_after)
        before = server.admin("/api/admin/export.jsonl")
        server.stop(kill=True)
        n = len(before.splitlines())
        print(f"killed the server after {args.kill_after:.0f} s: {n} trials committed",
              flush=True)
        server.start()
        after = server.admin("/api/admin/export.jsonl")
        st = status(server)
        print(f"restarted: export byte-identical: {after == before} ({len(before):,} bytes); "
              f"incomplete (in flight at the kill): {st.get('incomplete', 0)}", flush=True)
        log, _ = bots.communicate(timeout=600)
        st = status(server)
        want = 3 * args.participants
        print(log.strip())
        print(f"after the bots finished: {st.get('complete', 0)} of {want} trials committed, "
              f"{st.get('incomplete', 0)} incomplete, {st.get('open', 0)} open")
        final = server.admin("/api/admin/export.jsonl")
        print(f"the export before the kill is the start of the final one: "
              f"{final.startswith(before)}")
    finally:
        if bots.poll() is None:
            bots.kill()
        server.stop()


if __name__ == "__main__":
    main()
