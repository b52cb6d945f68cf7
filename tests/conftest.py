"""Shared fixtures."""

import os
from pathlib import Path

import pytest

import physim._brax  # noqa: F401  (brax, with mujoco's import-time print silenced)

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    """The reference test vectors: $PHYSIM_REFERENCE_DIR, else <repo>/../shared/reference."""
    override = os.environ.get("PHYSIM_REFERENCE_DIR")
    path = Path(override) if override else REPO_ROOT.parent / "shared" / "reference"
    if not (path / "hypotheses.json").is_file() or not (path / "conditions.json").is_file():
        pytest.fail(
            f"reference vectors not found in {path} (need hypotheses.json and conditions.json); "
            "set PHYSIM_REFERENCE_DIR to the folder that holds them",
            pytrace=False,
        )
    return path


# Property tests draw the same examples on every run (same seed, same result; no CI flakes).
from hypothesis import settings  # noqa: E402

settings.register_profile("physim", derandomize=True, deadline=None)
settings.load_profile("physim")
