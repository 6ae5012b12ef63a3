"""wipmj: a MuJoCo physics-validated testbench for wheeled inverted pendulum control."""

import hashlib
import os
import stat
import sys as _sys
import tempfile
from pathlib import Path

__version__ = "0.2.0"
# Every module of ours that the compiled engine (wipmj/loop/engine.py) imports at module level: their
# functions and constants are compiled into it (tests/test_engine.py checks the list is complete).
_COMPILED_SOURCES = (
    "wipmj/loop/engine.py", "wipmj/loop/records.py", "wipmj/loop/episode.py", "wipmj/loop/timeline.py",
    "wipmj/loop/external.py", "wipmj/robot/analytic.py", "wipmj/robot/estimator.py", "wipmj/robot/faults.py",
    "wipmj/robot/mixer.py", "wipmj/robot/mjlib.py", "wipmj/robot/model.py", "wipmj/robot/motor.py",
    "wipmj/robot/rolling.py",
    "wipmj/robot/sensors.py",
    "wipmj/loop/__init__.py", "wipmj/robot/__init__.py", "controllers/__init__.py",
    "controllers/base.py", "controllers/backstepping.py", "controllers/laws.py", "controllers/lqr.py",
    "controllers/reference.py", "controllers/speed_loop.py",
)  # fmt: skip


def _sources_digest() -> str:
    """A hash of every compiled source: the name of the cache directory that holds their machine code."""
    top = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for name in _COMPILED_SOURCES:
        digest.update(name.encode())
        digest.update((top / name).read_bytes())
    return digest.hexdigest()[:16]


def _private(path: Path) -> bool:
    """True for a real directory owned by this user that nobody else can write, in a parent that
    nobody else can rename it in (owned by us or root, and not writable by others unless sticky)."""
    try:
        own, parent = os.lstat(path), os.stat(path.parent)
    except OSError:
        return False
    uid = os.geteuid()
    others_write = stat.S_IWGRP | stat.S_IWOTH
    return (
        stat.S_ISDIR(own.st_mode)
        and own.st_uid == uid
        and not own.st_mode & others_write
        and parent.st_uid in (uid, 0)
        and (not parent.st_mode & others_write or bool(parent.st_mode & stat.S_ISVTX))
    )


def _numba_cache_dir() -> str:
    """Numba's on-disk cache for this version of the compiled sources, in a directory only we can write.

    Numba checks only the timestamp of the file holding the function it compiles, not of the
    functions that one calls (the laws, the estimator, ... in other files), and its index files
    are pickles, loaded as code. So the cache lives in <parent>/<hash of every compiled source>:
    parent is the user's NUMBA_CACHE_DIR if set (a worker inherits the full path, already keyed),
    else ~/.cache/wipmj/numba; the directory must be ours and private (_private), else the engine
    compiles into a fresh private temporary directory and says so in one line.
    """
    digest = _sources_digest()
    given = os.environ.get("NUMBA_CACHE_DIR")
    if given and Path(given).name == digest:
        path = Path(given)
    else:
        user_cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        parent = Path(given) if given else user_cache / "wipmj" / "numba"
        path = parent / digest
        try:
            path.mkdir(mode=0o700, parents=True, exist_ok=True)
        except OSError:
            pass
    if not _private(path):
        fallback = Path(tempfile.mkdtemp(prefix="wipmj-numba-")) / digest
        fallback.mkdir(mode=0o700)
        _sys.stderr.write(
            f"wipmj: compiled-code cache {path} is not a private directory of this user; "
            f"compiling into {fallback} instead\n"
        )
        path = fallback
    return str(path)


os.environ["NUMBA_CACHE_DIR"] = _numba_cache_dir()


def numba_holds(dispatcher, pattern: str) -> bool:
    """Whether numba's cache holds a compiled form of a cached njit function for its source as it is
    at its path (numba keys its index by the file's path and stamp: another checkout's entry, or an
    edited file's, does not count); if numba's internals moved, whether an index file matching
    pattern exists under the cache directory."""
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except Exception:  # noqa: BLE001 - numba's private API: fall back to the files
        import glob

        return bool(glob.glob(os.path.join(os.environ.get("NUMBA_CACHE_DIR", ""), "**", pattern), recursive=True))


def register_gymnasium() -> None:
    """Register wipmj/WheeledPendulum-v0 and its vector form with Gymnasium (idempotent). Done on
    `import wipmj` when gymnasium is already imported, and by `import wipmj.gym_env`: a run that
    does not use Gymnasium never imports it."""
    import gymnasium

    if "wipmj/WheeledPendulum-v0" not in gymnasium.registry:
        gymnasium.register(
            "wipmj/WheeledPendulum-v0",
            entry_point="wipmj.gym_env:WheeledPendulumEnv",
            vector_entry_point="wipmj.gym_env:WheeledPendulumVectorEnv",
        )


if "gymnasium" in _sys.modules:
    register_gymnasium()
