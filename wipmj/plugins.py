"""Your own controller as a plugin: ``--controller FILE.py:NAME`` or ``--controller package.module:NAME``.

NAME is a class or a factory called with the robot's parameters (WipParams, read from the MJCF)
and the scenario's [controller] table; what it returns must have the attributes of
controllers.base.Controller (docs/api.md).  Plugins are user code run in-process, by explicit
request only: nothing is ever imported from a log, a scenario file or a report.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

PROTOCOL = ("name", "state_names", "n_adaptive", "freeze_on_saturation", "initial_state", "output", "project")


class PluginError(ValueError):
    """A plugin that cannot be loaded or does not follow the controller protocol."""


def is_plugin(spec: str) -> bool:
    """A plugin spec is 'FILE.py:NAME' or 'package.module:NAME'."""
    return ":" in spec


def find(spec: str):
    """The class or factory a plugin spec names (imported, not called): PluginError if it is not there."""
    target, _, name = spec.rpartition(":")
    if not target or not name:
        raise PluginError(f"controller plugin {spec!r}: expected FILE.py:NAME or package.module:NAME")
    try:
        module = _module(target)
    except PluginError:
        raise
    except Exception as exc:  # user code: whatever it raises on import is reported in one line
        raise PluginError(
            f"controller plugin {spec!r}: importing {target} failed: {type(exc).__name__}: {exc}"
        ) from None
    factory = getattr(module, name, None)
    if factory is None:
        raise PluginError(f"controller plugin {spec!r}: {target} has no {name!r}")
    return factory


def load(spec: str, params, overrides: dict | None = None):
    """The controller a plugin spec names, built for the robot's parameters."""
    factory = find(spec)
    name = spec.rpartition(":")[2]
    try:
        ctrl = factory(params, dict(overrides or {}))
    except Exception as exc:
        raise PluginError(
            f"controller plugin {spec!r}: {name}(params, config) raised {type(exc).__name__}: {exc}"
        ) from None
    missing = [a for a in PROTOCOL if not hasattr(ctrl, a)]
    if missing:
        raise PluginError(
            f"controller plugin {spec!r}: the controller lacks {', '.join(missing)} (docs/controllers.md)"
        )
    return ctrl


def problem(spec: str) -> str | None:
    """What is wrong with a plugin, built for the robot of models/wip.xml and an empty config (None: nothing)."""
    from wipmj.robot import model

    try:
        load(spec, model.extract_params(model.load_model()), {})
    except PluginError as exc:
        return str(exc)
    return None


def _module(target: str):
    if target.endswith(".py"):
        path = Path(target)
        if not path.is_file():
            raise PluginError(f"controller plugin file not found: {target}")
        module_name = f"wipmj_plugin_{path.stem}"
        spec = importlib.util.spec_from_file_location(module_name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module  # so that worker processes and pickling find it
        spec.loader.exec_module(module)
        return module
    return importlib.import_module(target)
