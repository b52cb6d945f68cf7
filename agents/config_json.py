"""Run settings from a run folder's ``config.json``: one loader for every agent family."""

from __future__ import annotations

import dataclasses
import json
from typing import Optional


def config_from_json(cls, text: str, defaults: Optional[dict] = None):
    """``cls(**fields)`` of a run's config.json text (``cls`` a config dataclass), refusing
    fields ``cls`` does not have (ValueError); ``defaults`` fill fields that older runs did
    not write."""
    fields = {**(defaults or {}), **json.loads(text)}
    unknown = set(fields) - {f.name for f in dataclasses.fields(cls)}
    if unknown:
        raise ValueError(f"config.json has unknown {cls.__name__} fields {sorted(unknown)}")
    return cls(**fields)
