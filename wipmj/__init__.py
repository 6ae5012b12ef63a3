"""wipmj: a MuJoCo physics-validated testbench for wheeled inverted pendulum control."""

import hashlib
import os
import sys as _sys
from pathlib import Path

__version__ = "0.2.0"
# The modules whose functions the compiled engine compiles (wipmj/engine.py and what it calls).
_COMPILED_SOURCES = ("engine", "analytic", "estimator", "faults", "mixer", "rolling", "sensors")


def _numba_cache_dir() -> str:
    """Numba's on-disk cache, one directory per version of the compiled sources.

    Numba checks only the timestamp of the file holding the function it compiles, not of the
    functions that one calls (the laws, the estimator, ... in other files): keying the directory
    on a hash of every source file means an edit anywhere recompiles, and nothing stale is loaded.
    """
    root = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in [root / f"{name}.py" for name in _COMPILED_SOURCES] + [root.parent / "controllers" / "laws.py"]:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "wipmj" / "numba"
    return str(base / digest.hexdigest()[:16])


os.environ.setdefault("NUMBA_CACHE_DIR", _numba_cache_dir())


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
