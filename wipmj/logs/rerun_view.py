"""The Rerun view of an episode: the robot in 3D from the MJCF geometry, and time series laid
out like the paper's Figs. 2-3, through a blueprint.  Fed by arrays, so a live run and a
replay from MCAP produce the same recording.  Everything is logged with send_columns."""

from __future__ import annotations

import os
import sys

import numpy as np

# rerun-sdk logs a lost viewer connection itself, several lines at exit, after the one line we print
# for it; its logger reads RUST_LOG once, at import (the user's RUST_LOG, if set, stands).
_USER_RUST_LOG = os.environ.get("RUST_LOG")
if _USER_RUST_LOG is None:
    os.environ["RUST_LOG"] = "warn,re_grpc_client=off,re_sdk::recording_stream=off"
import rerun as rr  # noqa: E402
import rerun.blueprint as rrb  # noqa: E402

if _USER_RUST_LOG is None:
    del os.environ["RUST_LOG"]  # not for a spawned viewer

from wipmj.output import RerunError  # noqa: E402
from wipmj.robot.geometry import quat_about_y  # noqa: E402

TIMELINE = "sim_time"
EVENTS = "events"  # the episode's events, a TextLog; also marked on the tilt plot (EVENT_MARKS)
EVENT_MARKS = "plots/tilt/events"
EVENTS_TOPIC = "/events"  # the MCAP's channel of them (foxglove.Log)
LEVELS = {"info": rr.TextLogLevel.INFO, "warning": rr.TextLogLevel.WARN, "error": rr.TextLogLevel.ERROR}
LEVEL_COLORS = {"info": [40, 140, 255], "warning": [255, 160, 0], "error": [230, 40, 40]}

# panel entity -> title; the series under each are logged by log_series
PANELS = {
    "plots/tilt": "tilt alpha [deg]",
    "plots/tilt_rate": "tilt rate [deg/s]",
    "plots/velocity": "forward velocity v [m/s]",
    "plots/displacement": "displacement s [m]",
    "plots/wheel_torque": "wheel torques [N m]",
    "plots/estimates": "parameter estimates / true value (upright)",
    "plots/heading": "heading theta [rad]",
    "plots/heading_error": "heading error [rad]",
}


# The 3D eye: fixed, ~3.9 m from the middle of the paper scenario's circle (radius ~0.7 m, left of the start),
# so the robot (1 m tall) is a third of the panel's height wherever it is on it. Left to the scene's bounds
# the eye frames the 10 m ground, the robot a few dozen pixels; and rerun 0.41's tracking_entity, with
# the view's time range (the path so far), follows the robot's first pose, not its current one.
EYE, EYE_TARGET = [-2.4, -2.2, 1.5], [0.0, 0.6, 0.4]


def blueprint() -> rrb.Blueprint:
    """The robot in 3D over the event log on the left (the 3D view shows everything up to the time cursor,
    so the path grows with time), the paper-style plots on the right, the estimates (8 series) in a
    wide panel of their own below them so that every legend entry fits."""
    # Legends where the data is not: the transients open at the left (tilt, rates, torques from their
    # initial values), the heading ramps up from the bottom left; so top right, and top left for heading.
    corner = {"plots/heading": rrb.Corner2D.LeftTop}

    def plot(path):
        return rrb.TimeSeriesView(origin=path, name=PANELS[path], plot_legend=corner.get(path, rrb.Corner2D.RightTop))

    so_far = rr.VisibleTimeRange(
        TIMELINE, start=rr.TimeRangeBoundary.infinite(), end=rr.TimeRangeBoundary.cursor_relative()
    )
    robot = rrb.Spatial3DView(
        origin="world",
        name="robot",
        time_ranges=so_far,
        eye_controls=rrb.EyeControls3D(position=EYE, look_target=EYE_TARGET),
    )
    grid = rrb.Grid(*(plot(p) for p in PANELS if p not in ("plots/estimates", "plots/heading_error")), grid_columns=2)
    bottom = rrb.Horizontal(plot("plots/heading_error"), plot("plots/estimates"), column_shares=[1, 2])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(robot, rrb.TextLogView(origin=EVENTS, name="events"), row_shares=[3, 1]),
            rrb.Vertical(grid, bottom, row_shares=[3, 2]),
            column_shares=[2, 3],
        ),
        collapse_panels=True,
    )


def _xyzw(wxyz) -> list[float]:
    w, x, y, z = wxyz
    return [x, y, z, w]


def log_static(rec: rr.RecordingStream, shapes) -> None:
    """Ground, robot shapes (in their body frames) and a heading arrow."""
    rec.log(
        "world/ground",
        rr.Boxes3D(half_sizes=[[5, 5, 0.0005]], centers=[[0, 0, -0.0005]], colors=[[200, 200, 200, 255]]),
        static=True,
    )
    for i, s in enumerate(shapes):
        path = "world/robot" if s.body == "pendulum" else f"world/robot/{s.body}"
        color = [int(255 * c) for c in s.rgba]
        if s.kind == "box":
            shape = rr.Boxes3D(half_sizes=[s.size], centers=[s.pos], quaternions=[_xyzw(s.quat_wxyz)], colors=[color])
        elif s.kind == "cylinder":
            shape = rr.Cylinders3D(
                lengths=[2 * s.size[1]],
                radii=[s.size[0]],
                centers=[s.pos],
                quaternions=[_xyzw(s.quat_wxyz)],
                colors=[color],
            )
        else:
            shape = rr.Ellipsoids3D(half_sizes=[[s.size[0]] * 3], centers=[s.pos], colors=[color])
        rec.log(f"{path}/shape_{i}", shape, static=True)
    rec.log(
        "world/robot/heading",
        rr.Arrows3D(origins=[[0, 0, 0]], vectors=[[0.6, 0, 0]], colors=[[220, 60, 60]]),
        static=True,
    )
    # The axle's path: its look is static, its points are on the timeline (log_series).
    rec.log("world/path", rr.Points3D.from_fields(radii=0.005, colors=[[30, 120, 30]]), static=True)
    # The events' marks: points on the tilt plot's zero line (their colours, by level, come with them).
    rec.log(EVENT_MARKS, rr.SeriesPoints(names="events", markers="diamond", marker_sizes=6), static=True)


def log_events(rec: rr.RecordingStream, events) -> None:
    """The events (wipmj.loop.events.Event) in the event log and as marks on the tilt plot, at their times.
    Only time, text and level: what a replay gets back from the MCAP's /events (events.from_log)."""
    if not events:
        return
    # whole nanoseconds, rounded: a live run's k * dt and a replay's ns * 1e-9 land on the same time
    ns = np.array([round(e.t_s * 1e9) for e in events], dtype="timedelta64[ns]")
    times = [rr.TimeColumn(TIMELINE, duration=ns)]
    levels = [e.level if e.level in LEVELS else "info" for e in events]
    rec.send_columns(
        EVENTS,
        indexes=times,
        columns=rr.TextLog.columns(text=[e.text for e in events], level=[LEVELS[v] for v in levels]),
    )
    rec.send_columns(
        EVENT_MARKS,
        indexes=times,
        columns=[
            *rr.Scalars.columns(scalars=np.zeros(len(events))),
            *rr.SeriesPoints.columns(colors=[LEVEL_COLORS[v] for v in levels]),
        ],
    )


def log_series(rec: rr.RecordingStream, a: dict, wheel_offsets) -> None:
    """Time series and robot transforms for the samples in the arrays ``a`` (see mcaplog.arrays_from_log)."""
    if len(a["t"]) == 0:
        return
    times = [rr.TimeColumn(TIMELINE, duration=a["t"])]

    def scalars(path, values):
        rec.send_columns(path, indexes=times, columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))

    state, est, ref = a["truth"], a["estimate"], a["reference"]
    scalars("plots/tilt/truth", np.degrees(state[:, 2]))
    scalars("plots/tilt/estimate", np.degrees(est[:, 2]))
    scalars("plots/tilt/reference", np.degrees(ref[:, 3]))
    scalars("plots/tilt_rate/truth", np.degrees(state[:, 5]))
    scalars("plots/tilt_rate/estimate", np.degrees(est[:, 5]))
    scalars("plots/velocity/truth", state[:, 4])
    scalars("plots/velocity/estimate", est[:, 4])
    scalars("plots/displacement/truth", state[:, 1])
    scalars("plots/displacement/estimate", est[:, 1])
    scalars("plots/wheel_torque/left", a["tau_wheels"][:, 0])
    scalars("plots/wheel_torque/right", a["tau_wheels"][:, 1])
    truth = list(a.get("true_estimates") or [])
    for i, name in enumerate(a["estimate_names"]):
        true = truth[i] if i < len(truth) else None
        scale = true if true else 1.0  # relative to the true value where one is known (1 = exact)
        scalars(f"plots/estimates/{name}", a["estimates"][:, i] / scale)
    scalars("plots/heading/truth", state[:, 0])
    scalars("plots/heading/reference", ref[:, 0])
    scalars("plots/heading/estimate", est[:, 0])
    scalars("plots/heading_error/error", state[:, 0] - ref[:, 0])

    q = a["qpos"]
    rec.send_columns(
        "world/robot",
        indexes=times,
        columns=rr.Transform3D.columns(translation=q[:, 0:3], quaternion=q[:, [4, 5, 6, 3]]),
    )
    rec.send_columns("world/path", indexes=times, columns=rr.Points3D.columns(positions=q[:, 0:3] * [1, 1, 0]))
    for j, (wheel, offset) in enumerate(wheel_offsets.items()):
        quat = quat_about_y(q[:, 7 + j])[:, [1, 2, 3, 0]]
        rec.send_columns(
            f"world/robot/{wheel}",
            indexes=times,
            columns=rr.Transform3D.columns(translation=np.tile(offset, (len(q), 1)), quaternion=quat),
        )


def _check_listening(url: str) -> None:
    """RerunError unless something accepts TCP connections at url's host and port: rerun-sdk would
    retry in the background and print its own errors at exit, after ours."""
    import socket
    import urllib.parse

    try:
        parts = urllib.parse.urlsplit(url.removeprefix("rerun+"))
        host, port = parts.hostname, parts.port or {"http": 80, "https": 443}.get(parts.scheme)
    except ValueError as exc:
        raise RerunError(f"--rerun-connect {url!r}: {exc} (expected e.g. rerun+http://127.0.0.1:9876/proxy)") from None
    if not host or not port:
        raise RerunError(f"--rerun-connect {url!r}: no host and port (expected e.g. rerun+http://127.0.0.1:9876/proxy)")
    try:
        socket.create_connection((host, port), timeout=5).close()
    except OSError as exc:
        raise RerunError(
            f"nothing listening at {host}:{port} ({exc.strerror or exc}); is a viewer running? "
            "rerun --serve-web, or --rrd FILE"
        ) from None


def open_stream(app_id: str, rrd: str | None = None, spawn: bool = False, connect: str | None = None):
    """A recording that saves to rrd, spawns a viewer, or connects to one (URL)."""
    if connect:
        _check_listening(connect)
    rec = rr.RecordingStream(app_id.replace("/", "_"))
    try:
        if rrd:
            rec.save(rrd, default_blueprint=blueprint())
        elif connect:
            rec.connect_grpc(connect, default_blueprint=blueprint())
        elif spawn:
            # The viewer ships in this environment's bin/ (rerun-sdk), which need not be on PATH.
            os.environ["PATH"] = os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", "")
            rec.spawn(default_blueprint=blueprint())
    except (RuntimeError, OSError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RerunError(f"cannot open the Rerun output: {first} (--rrd FILE saves without a viewer)") from None
    return rec


def replay(path, open_recording, rows: int = 4000, progress=None):
    """Stream the MCAP log at path into the recording open_recording(log) makes, a block of samples
    at a time (memory does not grow with the log's length); returns (log, the recording, samples replayed). The
    recording is opened once the log's model is read, so a log that is no episode writes nothing;
    rows: samples per block; progress(samples so far, log) after each."""
    from wipmj.logs import mcaplog
    from wipmj.loop import events
    from wipmj.robot import geometry, model

    view = {}

    def start(log):
        xml = log.attachments.get("model.xml")
        if xml is None:
            raise mcaplog.LogError(
                f"{path}: no model.xml attachment ahead of the messages (the 3D view needs the robot)"
            )
        try:
            mj = model.load_model_from_string(xml.decode("utf-8"))
        except (UnicodeDecodeError, model.ModelError) as exc:
            raise mcaplog.LogError(f"{path}: the attached model.xml is damaged ({str(exc).splitlines()[0]})") from None
        view["rec"], view["offsets"] = open_recording(log), geometry.wheel_offsets(mj)
        log_static(view["rec"], geometry.robot_shapes(mj))

    def emit(arrays, log):
        if not view:
            start(log)
        log_series(view["rec"], arrays, view["offsets"])
        if progress is not None:
            progress(blocks.samples, log)

    def on_message(topic, msg, log):
        if topic != EVENTS_TOPIC:
            return blocks(topic, msg, log)
        if not view:
            start(log)
        log_events(view["rec"], [events.from_log(msg, int(log.meta.get("start_time_ns", 0)))])

    blocks = mcaplog.EpisodeBlocks(emit, rows)
    # (a log older than the events has no /events: nothing to read there)
    log = mcaplog.read_log(path, topics={*mcaplog.EPISODE_TOPICS, EVENTS_TOPIC}, on_message=on_message)
    blocks.finish(log)
    return log, view["rec"], blocks.samples


class RerunSink:
    """Runner sink streaming blocks of an episode to Rerun as they are simulated; events: an
    EventDetector (wipmj.loop.events) whose events go to the event log, or None for none."""

    def __init__(self, rec: rr.RecordingStream, shapes, wheel_offsets, estimate_names, dt: float, truth=None,
                 *, events=None):  # fmt: skip
        self.rec, self.wheel_offsets, self.dt = rec, wheel_offsets, dt
        self.names = list(estimate_names)
        self.truth = list(truth or [])
        self.events = events
        log_static(rec, shapes)

    def block(self, rec_arrays: dict, start: int, stop: int) -> None:
        """Send steps [start, stop) (rec_arrays' rows)."""
        a = dict(rec_arrays)
        a["t"] = np.arange(start, stop) * self.dt
        a["estimate_names"] = self.names
        a["true_estimates"] = self.truth
        log_series(self.rec, a, self.wheel_offsets)
        if self.events is not None:
            log_events(self.rec, self.events.block(rec_arrays, start, stop))

    def close(self, summary=None) -> None:
        """The end's events (as the MCAP log has them: only with a summary), and flush the recording."""
        if self.events is not None and summary is not None:
            log_events(self.rec, self.events.close(summary))
        try:
            self.rec.flush(timeout_sec=10.0)
        except RuntimeError as exc:  # the viewer went away (or never came up): the episode's other outputs stand
            first = str(exc).strip().splitlines()[0]
            print(f"wipmj: warning: Rerun viewer unreachable, live view incomplete ({first})", file=sys.stderr)
