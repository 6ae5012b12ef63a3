"""Your own controller as a plugin: ``--controller FILE.py:NAME`` or ``--controller package.module:NAME``
(and, in the Python API, the class, the factory or the controller object itself: `build`).

NAME is a class or a factory called with the robot's parameters (WipParams, read from the MJCF)
and the scenario's [controller] table; what it returns must have the attributes of
controllers.base.Controller (docs/api.md).  A plugin file's own folder is on its import path (it
can import a module next to it), and package.module is found on sys.path, PYTHONPATH and the working
directory.  Plugins are user code run in-process, by explicit request only: nothing is ever imported
from a log, a scenario file or a report.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path

PROTOCOL = ("name", "state_names", "n_adaptive", "freeze_on_saturation", "initial_state", "output", "project")


class PluginError(ValueError):
    """A plugin that cannot be loaded or does not follow the controller protocol."""


class NotAController(PluginError, TypeError):
    """An object given as a controller that is neither a controller nor something that builds one."""


def is_plugin(spec) -> bool:
    """A plugin spec is 'FILE.py:NAME' or 'package.module:NAME'."""
    return isinstance(spec, str) and ":" in spec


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
        raise _with_cause(
            PluginError(f"controller plugin {spec!r}: importing {target} failed: {type(exc).__name__}: {exc}"), exc
        ) from None
    factory = getattr(module, name, None)
    if factory is None:
        here = sorted(n for n, v in vars(module).items() if callable(v) and not n.startswith("_")
                      and getattr(v, "__module__", None) == module.__name__)  # fmt: skip
        has = f"; it has {', '.join(here)}" if here else "; it defines no class or function"
        raise PluginError(f"controller plugin {spec!r}: {target} has no {name!r}{has}")
    return factory


def load(spec: str, params, overrides: dict | None = None):
    """The controller a plugin spec names, built for the robot's parameters."""
    return _call(find(spec), spec.rpartition(":")[2], f"controller plugin {spec!r}", params, overrides)


def is_controller(obj) -> bool:
    """An object that is a controller already (not a class, which has the attributes too)."""
    return not isinstance(obj, type) and all(hasattr(obj, a) for a in PROTOCOL)


def build(obj, params, overrides: dict | None = None):
    """A controller from an object: a controller (returned as it is), or a class or factory called
    (params, config); PluginError for anything else."""
    if is_controller(obj):
        return obj
    if not callable(obj):
        missing = ", ".join(a for a in PROTOCOL if not hasattr(obj, a))
        raise NotAController(
            f"controller: a {type(obj).__name__} object is not a controller (it lacks {missing}); expected a name, "
            "FILE.py:NAME, package.module:NAME, a class or factory called (params, config), or a controller"
        )
    name = getattr(obj, "__qualname__", type(obj).__name__)
    return _call(obj, name, f"controller {name}", params, overrides)


def _call(factory, name: str, what: str, params, overrides):
    try:
        ctrl = factory(params, dict(overrides or {}))
    except Exception as exc:
        raise _with_cause(
            PluginError(f"{what}: {name}(params, config) raised {type(exc).__name__}: {exc}"), exc
        ) from None
    missing = [a for a in PROTOCOL if not hasattr(ctrl, a)]
    if missing:
        raise PluginError(f"{what}: the controller lacks {', '.join(missing)} (docs/controllers.md)")
    return ctrl


def _with_cause(error: PluginError, cause: BaseException) -> PluginError:
    """The one-line error, holding the user's exception for --traceback (`cause`; not chained, so an
    uncaught one still prints one message)."""
    error.cause = cause
    return error


def spec_of(obj) -> str:
    """The plugin spec that names a class or factory for another process (FILE.py:NAME, or
    module:NAME for an importable module); PluginError where there is none (defined in the script
    being run, or not at the top level of its module)."""
    import inspect

    name, module = getattr(obj, "__qualname__", ""), sys.modules.get(getattr(obj, "__module__", ""))
    if not name or "." in name or "<" in name or module is None or getattr(module, name, None) is not obj:
        raise PluginError(f"controller {obj!r}: worker processes find a class or factory by its module and "
                          "name: define it at the top level of a module")  # fmt: skip
    if module.__name__ == "__main__":
        raise PluginError(f"controller {name}: defined in the script being run, which worker processes would "
                          "run again; move it to a module of its own (FILE.py:NAME)")  # fmt: skip
    if module.__name__.startswith(_FILE_MODULE):
        return f"{inspect.getsourcefile(obj)}:{name}"
    return f"{module.__name__}:{name}"


def problem(spec: str) -> str | None:
    """What is wrong with a plugin, built for the robot of models/wip.xml and an empty config (None: nothing)."""
    from wipmj.robot import model

    try:
        load(spec, model.extract_params(model.load_model()), {})
    except PluginError as exc:
        return str(exc)
    return None


_FILE_MODULE = "wipmj_plugin_"


def _module(target: str):
    if target.endswith(".py"):
        path = Path(target)
        if not path.is_file():
            raise PluginError(f"controller plugin file not found: {target}")
        folder = str(path.resolve().parent)  # as `python FILE.py` would: it imports what lies next to it
        if folder not in sys.path:
            sys.path.insert(0, folder)
        module_name = f"{_FILE_MODULE}{path.stem}"
        spec = importlib.util.spec_from_file_location(module_name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module  # so that worker processes and pickling find it
        spec.loader.exec_module(module)
        return module
    if "" not in sys.path and os.getcwd() not in sys.path:  # the `wipmj` command has its bin/ there instead
        sys.path.append(os.getcwd())
    return importlib.import_module(target)
