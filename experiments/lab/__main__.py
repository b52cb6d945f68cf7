"""``python -m experiments.lab --db runs/lab.sqlite [--port 8000] [--host 127.0.0.1] [--study FILE]``
serves a study (default: physim's own task); ``python -m experiments.lab export --db DB --out DIR``
writes trials.csv and frames.csv of its committed trials."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from experiments.lab.study import STUDIES, StudyError, load_study


def serve(argv) -> None:
    ap = argparse.ArgumentParser(prog="python -m experiments.lab",
                                 description="Serve a puck-world study to browsers.")
    ap.add_argument("--db", required=True, help="the SQLite file (created if missing)")
    ap.add_argument("--port", type=int, default=8000)
    ap.add_argument("--host", default="127.0.0.1",
                    help="address to listen on (default 127.0.0.1; 0.0.0.0 for all)")
    ap.add_argument("--study", default=None,
                    help=f"a study JSON file, or a shipped study's name "
                         f"({', '.join(sorted(p.stem for p in STUDIES.glob('*.json')))}); "
                         f"default physim")
    ap.add_argument("--scores", default=None,
                    help="a score_humans output folder, for the replay page's observer curves")
    ap.add_argument("--sync", choices=("normal", "full"), default="normal",
                    help="SQLite durability: normal survives a killed server, full also a "
                         "power cut, at a higher latency (default normal)")
    ap.add_argument("--researcher-token", default=os.environ.get("PHYSIM_LAB_TOKEN"),
                    help="the token of the export and admin routes (default: $PHYSIM_LAB_TOKEN, "
                         "else a fresh one, printed)")
    args = ap.parse_args(argv)
    if not 0 < args.port < 65536:
        ap.error("--port must be in 1..65535")
    study_file = args.study
    if study_file is not None and not study_file.endswith(".json"):
        study_file = STUDIES / f"{study_file}.json"
    try:
        study = load_study(study_file)
    except StudyError as e:
        ap.error(str(e))
    import uvicorn

    from experiments.lab.app import create_app
    app = create_app(args.db, study, args.researcher_token,
                     Path(args.scores) if args.scores else None, args.sync)
    closed = app.state.store.close_open_trials()
    print(f"study {study.name!r} on {args.db} ({closed} interrupted trials marked incomplete)",
          file=sys.stderr)
    print(f"participants: http://{args.host}:{args.port}/   replay: "
          f"http://{args.host}:{args.port}/replay", file=sys.stderr)
    print(f"researcher token: {app.state.researcher_token}", file=sys.stderr, flush=True)
    uvicorn.run(app, host=args.host, port=args.port, log_level="warning", timeout_keep_alive=30)


def export(argv) -> None:
    ap = argparse.ArgumentParser(prog="python -m experiments.lab export",
                                 description="Write trials.csv and frames.csv of a study database.")
    ap.add_argument("--db", required=True)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    if not Path(args.db).exists():
        ap.error(f"no study database at {args.db}")
    from experiments.lab.games import export as run
    for p in run(args.db, args.out):
        print(p)


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "export":
        export(argv[1:])
    else:
        serve(argv)


if __name__ == "__main__":
    main()
