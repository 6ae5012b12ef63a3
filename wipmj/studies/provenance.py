"""What a result was computed from, so that --resume reuses only results of the same run.

A run's identity holds everything that changes its results: the wipmj version, the scenario's
text, the robot model's bytes, the controller (a plugin's file too) and the options. validate
stores it with every saved episode, sweep in design.json; --resume refuses, in one line naming
what differs, anything saved under another identity.
"""

from __future__ import annotations

import hashlib
from pathlib import Path


def digest(data: bytes) -> str:
    """A short content hash."""
    return hashlib.sha256(data).hexdigest()[:16]


def run_identity(scenario_text: str, model_path: str | Path | None, controller: str, **options) -> dict:
    """The identity of a run (JSON-ready): equal identities mean the same computation."""
    import wipmj
    from wipmj import plugins
    from wipmj.robot import model

    identity = {
        "wipmj": wipmj.__version__,
        "scenario_sha256": digest(scenario_text.encode()),
        "model_sha256": digest(Path(model_path or model.DEFAULT_MODEL).read_bytes()),
        "controller": controller,
    }
    target = controller.rpartition(":")[0] if plugins.is_plugin(controller) else ""
    if target.endswith(".py") and Path(target).is_file():
        identity["controller_sha256"] = digest(Path(target).read_bytes())
    return {**identity, **options}


def differences(saved: dict | None, current: dict) -> list[str]:
    """The keys whose values differ (a missing saved identity differs in everything)."""
    if saved is None:
        return ["identity (none saved: an older wipmj, or not a result of this command)"]
    keys = list(dict.fromkeys([*current, *saved]))
    return [k for k in keys if saved.get(k) != current.get(k)]
