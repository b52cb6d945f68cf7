"""The study server: people play the puck world in their browsers (docs/lab.md).

``python -m experiments.lab --db runs/lab.sqlite [--port 8000] [--host H] [--study FILE]``
serves a study; ``python -m experiments.lab export --db DB --out DIR`` writes its tables.
Modules: ``study`` (study files, each participant's plan), ``store`` (the SQLite database),
``app`` (the FastAPI routes), ``games`` (stored trials as ``physim.gamelog.GameLog`` and the
exports; ``read_games``), ``browser`` (driving the page in the system's Chromium), ``fidelity``
(replaying browser trials in physim), ``engines`` (the browser engine against physim),
``crash`` (kill -9 under load), ``analysis`` (a worked pandas analysis of an export). The page
itself is the repository's ``lab/`` folder, so the server runs from a checkout.
"""

from experiments.lab.games import read_games

__all__ = ["read_games"]
