"""Write viewer layouts for wipmj logs and live runs, one per controller, in two forms made from one
description: Foxglove's (foxglove-sdk's layout types) and Lichtblick's (its LayoutData: a Mosaic
tree of panel ids and each panel's config). Panels: a 3D view following the robot, the scenario's
events, plots of tilt, heading, wheel torques and, where the controller has any, its estimates.

    python scripts/layouts.py                     # docs/layouts/{foxglove,lichtblick}/<controller>.json
    python scripts/layouts.py --controller my.py:MyLaw --out DIR    # your controller's, in DIR
"""

from __future__ import annotations

import argparse
import json
import re
from dataclasses import dataclass
from pathlib import Path

import foxglove.layouts as fl

DOCS = Path(__file__).resolve().parents[1] / "docs" / "layouts"


# --- the description: what both forms show --------------------------------------------------------
@dataclass(frozen=True)
class Plot:
    title: str
    series: tuple[tuple[str, str], ...]  # (message path, label)
    y_label: str


@dataclass(frozen=True)
class Scene:
    title: str
    follow_frame: str  # a frame of /tf: the view moves with it
    topics: tuple[str, ...]  # drawn; Lichtblick hides every topic a layout does not make visible
    distance: float = 2.5
    phi: float = 60.0
    theta_offset: float = 45.0


@dataclass(frozen=True)
class Log:
    title: str
    topic: str


@dataclass(frozen=True)
class Split:
    direction: str  # "row": side by side; "column": stacked
    items: tuple[tuple[float, Plot | Scene | Log | Split], ...]  # (proportion, content)


def estimate_paths(state_names) -> tuple[tuple[str, str], ...]:
    """The message paths of a controller's estimates: /adaptation.estimates.<field_name(name)>."""
    from wipmj.logs.mcaplog import field_name

    return tuple((f"/adaptation.estimates.{field_name(n)}", n) for n in state_names)


def describe(state_names) -> Split:
    """The layout for a controller with these state names (none: no estimates plot)."""
    plots = [
        Plot("tilt", (("/truth.zeta[2]", "alpha (truth)"), ("/estimate.zeta[2]", "alpha (estimate)")), "rad"),
        Plot("heading", (("/truth.zeta[0]", "theta"), ("/reference.theta_d[0]", "theta_d")), "rad"),
        Plot("wheel torques", (("/control.tau_l", "tau_l"), ("/control.tau_r", "tau_r")), "N m"),
    ]
    if state_names:
        plots.append(Plot("estimates", estimate_paths(state_names), "estimate"))
    # follows the body frame, so the view stays on the robot as it drives its circle
    robot = Scene("robot", follow_frame="pendulum", topics=("/scene", "/path"))
    left = Split("column", ((3, robot), (1, Log("events", "/events"))))
    return Split("row", ((1, left), (1, Split("column", tuple((1, p) for p in plots)))))


# --- Foxglove: foxglove-sdk's types -----------------------------------------------------------------
def foxglove(node: Split) -> fl.Layout:
    return fl.Layout(content=_foxglove(node))


def _foxglove(node):
    if isinstance(node, Split):
        items = [fl.SplitItem(proportion=p, content=_foxglove(c)) for p, c in node.items]
        return fl.SplitContainer(direction=node.direction, items=items)
    if isinstance(node, Plot):
        paths = [fl.PlotSeries(value=v, label=label, timestamp_method="receiveTime") for v, label in node.series]
        config = fl.PlotConfig(paths=paths, y_axis_label=node.y_label, show_legend=True, legend_display="top")
        return fl.PlotPanel(title=node.title, config=config)
    if isinstance(node, Scene):
        camera = fl.ThreeDeeCameraState(
            distance=node.distance, phi=node.phi, theta_offset=node.theta_offset, perspective=True
        )
        topics = {t: fl.BaseRendererSceneUpdateTopicSettings(visible=True) for t in node.topics}
        config = fl.ThreeDeeConfig(
            follow_tf=node.follow_frame, follow_mode="follow-position", camera_state=camera, topics=topics
        )
        return fl.ThreeDeePanel(title=node.title, config=config)
    return fl.LogPanel(title=node.title, config=fl.LogConfig(topic_to_render=node.topic, min_log_level=1))


# --- Lichtblick: its LayoutData (packages/suite-base/src/context/CurrentLayoutContext/actions.ts) ---
TITLE = "lichtblickPanelTitle"  # PANEL_TITLE_CONFIG_KEY, packages/suite-base/src/util/layout.ts
# The defaults Lichtblick fills in (ThreeDeeRender/camera.ts, renderables/PublishSettings.ts),
# written out so the file holds a whole config.
CAMERA = {
    "distance": 20.0,
    "perspective": True,
    "phi": 60.0,
    "target": [0, 0, 0],
    "targetOffset": [0, 0, 0],
    "targetOrientation": [0, 0, 0, 1],
    "thetaOffset": 45.0,
    "fovy": 45.0,
    "near": 0.5,
    "far": 5000.0,
}
PUBLISH = {
    "type": "point",
    "poseTopic": "/move_base_simple/goal",
    "pointTopic": "/clicked_point",
    "poseEstimateTopic": "/initialpose",
    "poseEstimateXDeviation": 0.5,
    "poseEstimateYDeviation": 0.5,
    "poseEstimateThetaDeviation": 0.26179939,
}


def lichtblick(node: Split) -> dict:
    config_by_id: dict[str, dict] = {}
    layout = _mosaic(node, config_by_id)
    return {
        "configById": config_by_id,
        "layout": layout,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},  # required by Lichtblick's import (validateLayoutData)
    }


def _mosaic(node, config_by_id: dict):
    """A Mosaic tree is binary: an n-item split becomes the first item and a split of the rest."""
    if isinstance(node, Split):
        (share, first), *rest = node.items
        if not rest:
            return _mosaic(first, config_by_id)
        rest_share = sum(p for p, _ in rest)
        return {
            "direction": node.direction,
            "first": _mosaic(first, config_by_id),
            "second": _mosaic(Split(node.direction, tuple(rest)), config_by_id),
            "splitPercentage": round(100 * share / (share + rest_share), 3),
        }
    panel_type, config = _lichtblick_panel(node)
    panel_id = f"{panel_type}!{re.sub(r'[^a-z0-9]', '', node.title.lower())}"  # "<type>!<anything>"
    assert panel_id not in config_by_id, f"two panels with the id {panel_id}: give them different titles"
    config_by_id[panel_id] = {**config, TITLE: node.title}
    return panel_id


def _lichtblick_panel(node) -> tuple[str, dict]:
    if isinstance(node, Plot):
        paths = [{"value": v, "enabled": True, "timestampMethod": "receiveTime", "label": lb} for v, lb in node.series]
        return "Plot", {
            "paths": paths,
            "showLegend": True,
            "legendDisplay": "top",
            "showPlotValuesInLegend": False,
            "showXAxisLabels": True,
            "showYAxisLabels": True,
            "isSynced": True,
            "xAxisVal": "timestamp",
            "sidebarDimension": 240,
            "yAxisLabel": node.y_label,
        }
    if isinstance(node, Scene):
        camera = {**CAMERA, "distance": node.distance, "phi": node.phi, "thetaOffset": node.theta_offset}
        return "3D", {
            "cameraState": camera,
            "followTf": node.follow_frame,
            "followMode": "follow-position",
            "scene": {},
            "transforms": {},
            "topics": {t: {"visible": True} for t in node.topics},
            "layers": {},
            "publish": PUBLISH,
            "imageMode": {},
        }
    return "RosOut", {"searchTerms": [], "minLogLevel": 1, "topicToRender": node.topic}  # the Log panel's type


# --- files ------------------------------------------------------------------------------------------
def state_names(controller: str) -> tuple[str, ...]:
    """The state names of a built-in controller or a plugin (FILE.py:NAME), built for the default robot."""
    from wipmj import catalog
    from wipmj.robot.model import extract_params, load_model

    return tuple(catalog.make_controller(controller, extract_params(load_model())).state_names)


def texts(controller: str) -> dict[str, str]:
    """{"foxglove": JSON, "lichtblick": JSON}: the files for one controller."""
    node = describe(state_names(controller))
    return {
        "foxglove": json.dumps(json.loads(foxglove(node).to_json()), indent=2) + "\n",
        "lichtblick": json.dumps(lichtblick(node), indent=2) + "\n",
    }


def main(argv=None) -> None:
    from wipmj import catalog

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--controller", action="append", metavar="NAME", help="a controller or FILE.py:NAME (default: every built-in)"
    )
    parser.add_argument("--out", type=Path, default=DOCS, metavar="DIR", help=f"directory (default {DOCS})")
    args = parser.parse_args(argv)
    for controller in args.controller or catalog.CONTROLLERS:
        for viewer, text in texts(controller).items():
            path = args.out / viewer / f"{controller.rpartition(':')[2]}.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
            print(f"wrote {path}")


if __name__ == "__main__":
    main()
