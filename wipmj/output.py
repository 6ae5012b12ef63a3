"""Writing results: atomic files (a killed run never leaves half a report), only over regular files."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import os
import re
import stat
import tempfile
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


_KINDS = {stat.S_IFDIR: "a directory", stat.S_IFCHR: "a character device", stat.S_IFBLK: "a block device",
          stat.S_IFIFO: "a named pipe", stat.S_IFSOCK: "a socket"}  # fmt: skip


def check_replaceable(path: Path, what: str | None = None) -> None:
    """OutputError unless path is absent or a regular file (through links): results never replace a
    device, a pipe, a socket or a directory."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return
    except OSError:
        return  # unreadable: the write itself says why
    if not stat.S_ISREG(mode):
        kind = _KINDS.get(stat.S_IFMT(mode), "not a regular file")
        raise OutputError(f"{what + ' ' if what else ''}{str(path)!r} is {kind}; expected a new or regular file")


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()


@contextlib.contextmanager
def _beside(path):
    """(fd, name) of a temporary file for path's new content: created exclusively, with an
    unpredictable name, beside path (never followed through a link), renamed over path when the
    block ends without error and removed otherwise. OSError becomes OutputError naming path."""
    path = Path(path)
    with writing(path):
        check_replaceable(path)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
        try:
            os.fchmod(fd, _FILE_MODE)  # as an ordinary open() would create it, not mkstemp's 0600
            yield fd, tmp
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise


@contextlib.contextmanager
def atomic(path, binary: bool = False):
    """A file object to write path's new content to, replacing path only once complete (_beside)."""
    with (
        _beside(path) as (fd, _),
        os.fdopen(fd, "wb" if binary else "w", **({} if binary else {"encoding": "utf-8"})) as f,
    ):
        yield f


@contextlib.contextmanager
def atomic_path(path):
    """The name of the temporary file (_beside) for a writer that opens files by name itself."""
    with _beside(path) as (fd, tmp):
        os.close(fd)
        yield tmp


def write_json(path: Path, data: dict) -> None:
    """Atomic JSON write; non-finite floats become null."""
    text = json.dumps(_finite(data), indent=2, default=_json_default)
    with atomic(path) as f:
        f.write(text + "\n")


def to_json(data) -> str:
    """data as JSON text that reads back as it was: NaN stays NaN, numpy scalars become Python's."""
    return json.dumps(data, default=_json_default)


def write_text(path: Path, text: str) -> None:
    """Atomic text write."""
    with atomic(path) as f:
        f.write(text)


def save_figure(fig, path, dpi: int) -> None:
    """Atomic PNG of a matplotlib figure (a full disk leaves no empty or partial PNG)."""
    with atomic(path, binary=True) as f:
        fig.savefig(f, format="png", dpi=dpi)


_UNSAFE = re.compile(r"[^A-Za-z0-9_.@+-]+")


def file_safe(name: str) -> str:
    """name as a file name on any system: letters, digits and _ . @ + - stay, every other run
    (':', '/', spaces) becomes '_'. Then two names could read the same, so a changed name gets a
    short hash of the original: pd_balancer.py:PDBalancer -> pd_balancer.py_PDBalancer-<6 hex>."""
    safe = _UNSAFE.sub("_", name).strip("._-") or "_"
    return safe if safe == name else f"{safe}-{hashlib.sha256(name.encode()).hexdigest()[:6]}"


def _finite(o):
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


LOCK_NAME = ".wipmj.lock"


@contextlib.contextmanager
def exclusive(directory: Path, what: str = "--out"):
    """Hold directory's lock file for the block: a second run into the same directory is refused
    (OutputError naming the holder's PID) instead of the two corrupting each other's results."""
    path = Path(directory) / LOCK_NAME
    with writing(path):
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    try:
        try:
            # A POSIX record lock belongs to this process: forked workers do not inherit it (a flock
            # would be shared with them and outlive the run in a lingering worker).
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise OutputError(
                f"{what} {str(directory)!r} is in use by another wipmj run (PID {holder}); wait for it to end "
                "or choose another directory"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock
