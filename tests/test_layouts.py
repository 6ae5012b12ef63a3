"""The shipped layouts (docs/layouts, made by scripts/layouts.py) open in their viewers and show a log.

Foxglove's form is foxglove-sdk's own: it rebuilds from foxglove.layouts' types to the same JSON.
Lichtblick's form passes the checks its import and its panels make, encoded below from its source
(github.com/lichtblick-suite/lichtblick, commit 66adecb99, paths under packages/suite-base/src/).
Every message path, topic and frame either form names is in a real log of that controller."""

import dataclasses
import importlib.util
import json
import re
import sys
import types
import typing
from numbers import Real
from pathlib import Path

import foxglove.layouts as fl
import pytest

from tests.conftest import recorded_episode
from wipmj import catalog
from wipmj.logs.mcaplog import read_log

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("layouts_script", ROOT / "scripts" / "layouts.py")
script = sys.modules["layouts_script"] = importlib.util.module_from_spec(_spec)  # dataclasses look it up there
_spec.loader.exec_module(script)

VIEWERS = ("foxglove", "lichtblick")


def shipped(viewer: str, controller: str) -> dict:
    return json.loads((script.DOCS / viewer / f"{controller}.json").read_text())


def test_the_shipped_files_are_what_the_script_makes_now():
    for viewer in VIEWERS:  # one file per built-in controller, no leftovers
        assert sorted(p.stem for p in (script.DOCS / viewer).glob("*.json")) == sorted(catalog.CONTROLLERS)
    for controller in catalog.CONTROLLERS:
        for viewer, text in script.texts(controller).items():
            assert (script.DOCS / viewer / f"{controller}.json").read_text() == text, (
                f"{viewer}/{controller}.json is stale: run python scripts/layouts.py"
            )


def test_estimates_are_plotted_exactly_where_a_controller_has_them():
    for controller in catalog.CONTROLLERS:
        names = script.state_names(controller)
        expected = {"/adaptation.estimates." + re.sub(r"\W", "_", n, flags=re.ASCII) for n in names}
        plotted = {p for p in lichtblick_paths(shipped("lichtblick", controller)) if p.startswith("/adaptation")}
        assert plotted == expected, controller
    assert not script.state_names("lqr") and script.state_names("backstepping")


# --- Foxglove: the file is what foxglove-sdk makes of its own types ------------------------------------
def camel(name: str) -> str:
    head, *rest = name.split("_")
    return head + "".join(w[:1].upper() + w[1:] for w in rest)


def plain(obj):
    """The JSON foxglove-sdk writes for obj (a layout type, or a list or dict of them)."""
    if isinstance(obj, dict):
        return {k: plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [plain(v) for v in obj]
    return json.loads(obj.to_json()) if hasattr(obj, "to_json") else obj


def rebuild(tp, value):
    """value (a layout's JSON) as an object of foxglove.layouts' type tp. Keys the SDK does not know are
    dropped here, so a misspelt key shows as a difference between plain(rebuild(...)) and the file."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if isinstance(tp, type) and issubclass(tp, fl.BasePanel) and not dataclasses.is_dataclass(tp):
        # any built-in panel (fl.Panel, a custom panel taking any config, would accept anything)
        args, origin = tuple(c for c in tp.__subclasses__() if c is not fl.Panel), typing.Union
    if origin in (typing.Union, types.UnionType):
        for option in args:
            if option is type(None):
                continue
            try:
                built = rebuild(option, value)
            except (TypeError, ValueError, KeyError):
                continue
            if plain(built) == value:
                return built
        raise ValueError(f"{json.dumps(value)[:200]} is none of {tp}")
    if origin is typing.Literal:
        if value not in args:
            raise ValueError(f"{value!r} not in {args}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, list):
            raise TypeError(value)
        return origin(rebuild(args[0], v) for v in value) if origin is list else tuple(value)
    if origin is dict:
        if not isinstance(value, dict):
            raise TypeError(value)
        return {k: rebuild(args[1], v) for k, v in value.items()}
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise TypeError(value)
        hints = typing.get_type_hints(tp)
        fields = {camel(f.name): f.name for f in dataclasses.fields(tp)}
        return tp(**{fields[k]: rebuild(hints[fields[k]], v) for k, v in value.items() if k in fields})
    if tp is typing.Any or (tp is float and isinstance(value, Real) and not isinstance(value, bool)):
        return value
    if tp in (bool, str, int) and type(value) is tp:
        return value
    raise TypeError(f"{value!r} is not {tp}")


def check_foxglove(data: dict) -> None:
    assert plain(rebuild(fl.Layout, data)) == data, "not what foxglove.layouts makes: a key or value it lacks"


def foxglove_panels(node: dict):
    if node.get("type") == "split":
        for item in node["items"]:
            yield from foxglove_panels(item["content"])
    else:
        yield node


@pytest.mark.parametrize("controller", catalog.CONTROLLERS)
def test_the_foxglove_form_rebuilds_from_foxglove_sdk_types(controller):
    data = shipped("foxglove", controller)
    check_foxglove(data)
    panels = {p["panelType"]: p["config"] for p in foxglove_panels(data["content"])}
    assert {t for t, s in panels["ThreeDee"]["topics"].items() if s["visible"]} == {"/scene", "/path"}
    assert panels["Log"]["topicToRender"] == "/events"


# --- Lichtblick: the checks of its import and panels -------------------------------------------------
# panels/index.ts (getBuiltin): the panel types Lichtblick builds; a panel id is "<type>!<anything>"
# (util/layout.ts, getPanelTypeFromId)
LICHTBLICK_PANEL_TYPES = {
    "3D", "DiagnosticStatusPanel", "DiagnosticSummary", "Image", "Indicator", "Gauge", "Teleop", "map",
    "Parameters", "Plot", "PieChart", "Publish", "CallService", "RawMessages", "RawMessagesVirtual", "RosOut",
    "StateTransitions", "Table", "TopicGraph", "SourceInfo", "GlobalVariableSliderPanel", "NodePlayground", "Tab",
    "PlaybackPerformance",
}  # fmt: skip
TITLE = {"lichtblickPanelTitle": str}  # util/layout.ts, PANEL_TITLE_CONFIG_KEY: any panel's own title
NUMBER = (int, float)


def one_of(*allowed):
    return lambda v: v in allowed


def has(config: dict, required: dict, optional: dict, where: str) -> None:
    """config holds every required key and no key besides the optional ones, each of its type (a type,
    a tuple of types, or a predicate)."""
    for key in required:
        assert key in config, f"{where}: {key} missing"
    for key, value in config.items():
        kind = required.get(key, optional.get(key))
        assert kind is not None, f"{where}: {key} is no key of its config type"
        ok = kind(value) if callable(kind) and not isinstance(kind, type) else isinstance(value, kind)
        assert ok and not (isinstance(value, bool) and kind in (NUMBER, int, float)), f"{where}: {key}={value!r}"


def plot_path(path, where):  # panels/Plot/utils/config.ts: PlotPath; util/time.ts: TimestampMethod
    required = {"value": str, "enabled": bool, "timestampMethod": one_of("receiveTime", "headerStamp")}
    has(path, required, {"color": str, "label": str, "showLine": bool, "lineSize": NUMBER}, where)
    return True


def check_plot(config: dict, where: str) -> None:  # panels/Plot/utils/config.ts: PlotConfig
    required = {
        "paths": lambda ps: isinstance(ps, list) and all(plot_path(p, where) for p in ps),
        "showLegend": bool,
        "legendDisplay": one_of("floating", "top", "left", "none"),  # PlotLegendDisplay
        "showPlotValuesInLegend": bool,
        "showXAxisLabels": bool,
        "showYAxisLabels": bool,
        "isSynced": bool,
        "xAxisVal": one_of("timestamp", "index", "custom", "currentCustom"),  # PlotXAxisVal
        "sidebarDimension": NUMBER,
    }
    optional = {
        **TITLE,
        **dict.fromkeys(("minXValue", "maxXValue", "followingViewWidth"), NUMBER),
        **dict.fromkeys(("minYValue", "maxYValue"), (str, int, float)),
        "xAxisPath": lambda p: isinstance(p, dict) and {"value", "enabled"} == set(p),  # BasePlotPath
        "xAxisLabel": str,
        "yAxisLabel": str,
        "showSidebar": bool,  # DeprecatedPlotConfig
        "sidebarWidth": NUMBER,
    }
    has(config, required, optional, where)


def vector(n):
    return lambda v: isinstance(v, list) and len(v) == n and all(isinstance(x, NUMBER) for x in v)


def check_3d(config: dict, where: str) -> None:  # panels/ThreeDeeRender/IRenderer.ts: RendererConfig
    camera = {  # panels/ThreeDeeRender/camera.ts: CameraState
        **dict.fromkeys(("distance", "phi", "thetaOffset", "fovy", "near", "far"), NUMBER),
        "perspective": bool,
        "target": vector(3),
        "targetOffset": vector(3),
        "targetOrientation": vector(4),
    }
    publish = {  # RendererConfig["publish"]; renderables/PublishClickTool.ts: PublishClickType
        "type": one_of("pose_estimate", "pose", "point"),
        **dict.fromkeys(("poseTopic", "pointTopic", "poseEstimateTopic"), str),
        **dict.fromkeys(("poseEstimateXDeviation", "poseEstimateYDeviation", "poseEstimateThetaDeviation"), NUMBER),
    }

    def topics(value):  # topicName -> Partial<BaseSettings> (settings.ts); ours set BaseSettings' keys only
        for topic, settings in value.items():
            has(settings, {}, {"visible": bool, "frameLocked": bool}, f"{where} topics {topic}")
        return isinstance(value, dict)

    required = {
        "cameraState": lambda c: has(c, camera, {}, f"{where} cameraState") or True,
        "followMode": one_of("follow-pose", "follow-position", "follow-none"),  # FollowMode
        **dict.fromkeys(("scene", "transforms", "layers", "imageMode"), dict),
        "publish": lambda p: has(p, publish, {}, f"{where} publish") or True,
        "topics": topics,
    }
    has(config, required, {**TITLE, "followTf": str}, where)  # followTf: string | undefined


def check_log(config: dict, where: str) -> None:  # panels/Log/types.ts: Config; LogLevel 0 (UNKNOWN)..5 (FATAL)
    required = {"searchTerms": lambda s: isinstance(s, list) and all(isinstance(x, str) for x in s),
                "minLogLevel": one_of(0, 1, 2, 3, 4, 5)}  # fmt: skip
    has(config, required, {**TITLE, "topicToRender": str, "nameFilter": dict}, where)


# The panels ours use, by type: panels/ThreeDeeRender/index.tsx ("3D"), panels/Plot/index.tsx ("Plot"),
# panels/Log/index.tsx ("RosOut": the Log panel, its legacy name kept for old layouts)
PANEL_CHECKS = {"3D": check_3d, "Plot": check_plot, "RosOut": check_log}


def mosaic_leaves(node, where="layout") -> list[str]:
    """react-mosaic-component 6.2.0 (packages/suite-base/package.json): MosaicNode<string> is a panel id
    or {direction: "row" | "column", first, second, splitPercentage?} (walked in util/layout.ts)."""
    if isinstance(node, str):
        return [node]
    has(node, {"direction": one_of("row", "column"), "first": (str, dict), "second": (str, dict)},
        {"splitPercentage": lambda p: isinstance(p, NUMBER) and 0 <= p <= 100}, where)  # fmt: skip
    return mosaic_leaves(node["first"], where + ".first") + mosaic_leaves(node["second"], where + ".second")


def check_lichtblick(data: dict) -> None:
    # util/layout.ts, validateLayoutData: what "Import layout from file" accepts (hooks/useLayoutTransfer.tsx)
    assert isinstance(data, dict)
    for key in ("configById", "globalVariables"):
        assert isinstance(data.get(key), dict), f"missing or invalid {key}"
    assert isinstance(data.get("playbackConfig"), dict), "missing or invalid playbackConfig"
    assert isinstance(data["playbackConfig"].get("speed"), NUMBER), "missing or invalid playbackConfig"
    assert "userNodes" not in data or isinstance(data["userNodes"], dict), "invalid userNodes"
    assert isinstance(data.get("layout"), (str, dict, type(None))), "invalid layout"
    assert isinstance(data.get("version", 0), NUMBER), "invalid version"
    # context/CurrentLayoutContext/actions.ts, LayoutData: no other keys (savedProps: deprecated)
    assert set(data) <= {"configById", "layout", "globalVariables", "playbackConfig", "userNodes", "version"}
    leaves = mosaic_leaves(data["layout"])
    assert len(leaves) == len(set(leaves)), f"a panel id twice in the layout: {leaves}"
    assert set(leaves) == set(data["configById"]), "each panel of the layout has one config, and no config is spare"
    for panel_id, config in data["configById"].items():
        panel_type = panel_id.split("!")[0]
        assert "!" in panel_id and panel_type in LICHTBLICK_PANEL_TYPES, f"{panel_id}: no Lichtblick panel"
        PANEL_CHECKS[panel_type](config, panel_id)


def lichtblick_paths(data: dict) -> list[str]:
    return [
        p["value"] for panel_id, c in data["configById"].items() if panel_id.startswith("Plot!") for p in c["paths"]
    ]


@pytest.mark.parametrize("controller", catalog.CONTROLLERS)
def test_the_lichtblick_form_passes_lichtblick_s_checks(controller):
    data = shipped("lichtblick", controller)
    check_lichtblick(data)
    configs = {panel_id.split("!")[0]: c for panel_id, c in data["configById"].items()}
    assert {t for t, s in configs["3D"]["topics"].items() if s["visible"]} == {"/scene", "/path"}
    assert configs["RosOut"]["topicToRender"] == "/events"


def flipped(data, old: str, new: str):
    """data with the first key named old renamed new (depth first), or None if it has none."""
    if isinstance(data, dict):
        if old in data:
            return {(new if k == old else k): v for k, v in data.items()}
        for k, v in data.items():
            if (changed := flipped(v, old, new)) is not None:
                return {**data, k: changed}
    if isinstance(data, list):
        for i, v in enumerate(data):
            if (changed := flipped(v, old, new)) is not None:
                return [*data[:i], changed, *data[i + 1 :]]
    return None


@pytest.mark.parametrize(
    "viewer, old, new",
    [("foxglove", "followTf", "followTF"), ("foxglove", "topicToRender", "topic"), ("foxglove", "label", "name"),
     ("lichtblick", "timestampMethod", "timestampmethod"), ("lichtblick", "playbackConfig", "playback"),
     ("lichtblick", "followMode", "follow"), ("lichtblick", "thetaOffset", "theta"), ("lichtblick", "first", "one"),
     ("lichtblick", "minLogLevel", "level")],
)  # fmt: skip
def test_the_checks_fail_a_layout_with_a_wrong_key(viewer, old, new):
    data = flipped(shipped(viewer, "backstepping"), old, new)
    assert data is not None, old
    with pytest.raises((AssertionError, KeyError, ValueError)):
        (check_foxglove if viewer == "foxglove" else check_lichtblick)(data)


def test_the_checks_fail_a_wrong_value_or_a_spare_config():
    data = shipped("lichtblick", "backstepping")
    wrong = json.loads(json.dumps(data).replace('"receiveTime"', '"receivedTime"', 1))
    spare = {**data, "configById": {**data["configById"], "Plot!spare": data["configById"]["Plot!tilt"]}}
    unknown = {**data, "configById": {k.replace("RosOut!", "Log!"): v for k, v in data["configById"].items()}}
    for bad in (wrong, spare, unknown):
        with pytest.raises((AssertionError, KeyError)):
            check_lichtblick(bad)
    with pytest.raises((AssertionError, ValueError)):
        check_foxglove(json.loads(json.dumps(shipped("foxglove", "lqr")).replace('"ThreeDee"', '"3D"')))


# --- every path, topic and frame named is in a log ---------------------------------------------------
def foxglove_paths(data: dict) -> list[str]:
    return [p["value"] for panel in foxglove_panels(data["content"]) if panel["panelType"] == "Plot"
            for p in panel["config"]["paths"]]  # fmt: skip


def value_at(message: dict, path: str):
    """The value a message path ("/topic.field[index].field") names in a decoded message."""
    for part in path.split(".")[1:]:
        name, index = re.fullmatch(r"(\w+)(?:\[(\d+)\])?", part).groups()
        message = message[name]  # KeyError: the layout names a field the log lacks
        if index is not None:
            message = message[int(index)]
    return message


# One log per distinct set of estimates: the other panels are the same for every controller.
_BY_STATES = {}
for _c in catalog.CONTROLLERS:
    _BY_STATES.setdefault(script.state_names(_c), _c)


@pytest.mark.parametrize("controller", sorted(_BY_STATES.values()))
def test_every_path_topic_and_frame_a_layout_names_is_in_a_log(tmp_path, controller):
    path = tmp_path / "run.mcap"
    recorded_episode(path, duration=0.1, log_rate=100.0, controller=controller)
    log = read_log(path)
    fox, licht = shipped("foxglove", controller), shipped("lichtblick", controller)
    plotted = foxglove_paths(fox)
    assert plotted == lichtblick_paths(licht) and len(plotted) >= 6
    for value in plotted:
        assert isinstance(value_at(log.messages[value.split(".")[0]][-1], value), float), value
    panels = {p["panelType"]: p["config"] for p in foxglove_panels(fox["content"])}
    configs = {panel_id.split("!")[0]: c for panel_id, c in licht["configById"].items()}
    for three_d in (panels["ThreeDee"], configs["3D"]):
        assert three_d["followTf"] in {t["child_frame_id"] for t in log.messages["/tf"][-1]["transforms"]}
        for topic in three_d["topics"]:
            assert log.schemas[topic][0] == "foxglove.SceneUpdate", topic
    for topic in (panels["Log"]["topicToRender"], configs["RosOut"]["topicToRender"]):
        # the writer declares a channel with its first message: a 0.1 s run has no event yet
        assert topic == "/events" and topic not in log.counts or log.schemas[topic][0] == "foxglove.Log", topic
