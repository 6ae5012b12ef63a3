"""Writing results: atomic JSON and text files (a killed run never leaves half a report)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np


class OutputError(ValueError):
    """A result file that cannot be written (disk full, no permission, read-only): one line, exit 2."""


class RerunError(ValueError):
    """The Rerun viewer or output could not be opened (here, not in rerun_view: the CLI names it
    without importing rerun-sdk, which a run that does not use it should not load)."""


class writing:
    """Context manager: an OSError while writing `path` becomes an OutputError naming the file."""

    def __init__(self, path):
        self.path = path

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            reason = exc.strerror or str(exc) or type(exc).__name__
            raise OutputError(f"cannot write {self.path}: {reason} (errno {exc.errno})") from None
        return False


def _json_default(o):
    if isinstance(o, np.bool_ | np.integer | np.floating):
        return o.item()
    raise TypeError(type(o).__name__)


def write_json(path: Path, data: dict) -> None:
    """Atomic JSON write (temp file, then rename); non-finite floats become null."""
    tmp = path.with_name(path.name + ".tmp")
    text = json.dumps(_finite(data), indent=2, default=_json_default)
    with writing(path):
        tmp.write_text(text + "\n", encoding="utf-8")
        os.replace(tmp, path)


def write_text(path: Path, text: str) -> None:
    """Atomic text write (temp file, then rename)."""
    tmp = path.with_name(path.name + ".tmp")
    with writing(path):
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
