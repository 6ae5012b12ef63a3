"""Write docs/foxglove-layout.json: a Foxglove layout for wipmj logs and live runs (a 3D panel that
follows the robot; plots of tilt, heading, wheel torques and adaptive estimates), built with
foxglove-sdk's own layout types. Usage: python scripts/foxglove_layout.py [OUT.json]"""

import sys
from pathlib import Path

import foxglove.layouts as fl


def plot(title: str, series: list[tuple[str, str]], y_label: str) -> fl.SplitItem:
    paths = [fl.PlotSeries(value=path, label=label, timestamp_method="receiveTime") for path, label in series]
    config = fl.PlotConfig(paths=paths, y_axis_label=y_label, show_legend=True, legend_display="top")
    return fl.SplitItem(proportion=1, content=fl.PlotPanel(title=title, config=config))


def layout() -> fl.Layout:
    three_d = fl.ThreeDeePanel(
        title="robot",
        config=fl.ThreeDeeConfig(
            follow_tf="pendulum",  # the body frame of /tf: the view follows the robot round its circle
            follow_mode="follow-position",
            camera_state=fl.ThreeDeeCameraState(distance=2.5, phi=60.0, theta_offset=45.0, perspective=True),
        ),
    )
    # The estimates of the paper's law (backstepping); another controller's names are in /adaptation.
    estimates = [(f"/adaptation.estimates.{k}", k) for k in ("m11", "varpi", "theta1_friction", "theta2_friction")]
    plots = fl.SplitContainer(
        direction="column",
        items=[
            plot("tilt", [("/truth.zeta[2]", "alpha (truth)"), ("/estimate.zeta[2]", "alpha (estimate)")], "rad"),
            plot("heading", [("/truth.zeta[0]", "theta"), ("/reference.theta_d[0]", "theta_d")], "rad"),
            plot("wheel torques", [("/control.tau_l", "tau_l"), ("/control.tau_r", "tau_r")], "N m"),
            plot("adaptive estimates", estimates, "estimate"),
        ],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[fl.SplitItem(proportion=1, content=three_d), fl.SplitItem(proportion=1, content=plots)],
        )
    )


if __name__ == "__main__":
    out = Path(
        sys.argv[1] if len(sys.argv) > 1 else Path(__file__).resolve().parents[1] / "docs" / "foxglove-layout.json"
    )
    out.write_text(layout().to_json() + "\n", encoding="utf-8")
    print(f"wrote {out}")
