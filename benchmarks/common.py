"""Helpers the benchmark scripts share."""

from __future__ import annotations

import json
import os


def write_json(path: str | None, results: dict) -> None:
    """Write `results` to `path` (if given) atomically: a killed run leaves no half-written file."""
    if not path:
        return
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(results, f, indent=2)
    os.replace(tmp, path)
