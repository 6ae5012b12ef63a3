"""Writing results: atomic JSON and text files (a killed run never leaves half a report)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np


def _json_default(o):
    if isinstance(o, np.bool_ | np.integer | np.floating):
        return o.item()
    raise TypeError(type(o).__name__)


def write_json(path: Path, data: dict) -> None:
    """Atomic JSON write (temp file, then rename); non-finite floats become null."""
    tmp = path.with_name(path.name + ".tmp")
    text = json.dumps(_finite(data), indent=2, default=_json_default)
    tmp.write_text(text + "\n", encoding="utf-8")
    os.replace(tmp, path)


def write_text(path: Path, text: str) -> None:
    """Atomic text write (temp file, then rename)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _finite(o):
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o
