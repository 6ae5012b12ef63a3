"""An episode's events (wipmj/loop/events.py): the scenario's on their steps, a wheel's saturation
onsets across blocks, the end; and the same events in the MCAP's /events channel."""

import math

import numpy as np

from wipmj.loop.events import EventDetector, end_events, from_log
from wipmj.loop.timeline import Timeline

DT = 0.001


def blocks(detector, saturated, size=250):
    """Feed the detector the arrays in blocks as the runner does; all events in order."""
    n = len(saturated)
    tau = np.where(saturated, 20.0, 3.0)
    out = []
    for k0 in range(0, n, size):
        k1 = min(n, k0 + size)
        out += detector.block({"saturated": saturated[k0:k1], "tau_wheels": tau[k0:k1]}, k0, k1)
    return out


def test_repeated_pushes_and_a_fault_fall_on_their_steps():
    tl = Timeline(steps=5000, control_every=1, push_on=1000, push_off=1100, push_period=1500, push_n=50.0,
                  motor_on=3000, motor_left=1, motor_factor=0.5)  # fmt: skip
    events = blocks(EventDetector(tl, DT), np.zeros((5000, 2)))
    assert [(e.kind, round(e.t_s, 9)) for e in events] == [
        ("push", 1.0), ("push", 2.5), ("motor_fault", 3.0), ("push", 4.0)]  # fmt: skip
    assert events[0].text == "push 50 N along the heading for 0.1 s" and events[0].magnitude == 50.0
    assert events[2].wheel == "left" and "50%" in events[2].text


def test_a_saturation_onset_is_the_first_saturated_step_after_half_a_second_without():
    sat = np.zeros((3000, 2))
    sat[100:110, 0] = 1  # onset at 0.100 s
    sat[300, 0] = 1  # 0.19 s after the last: the same episode
    sat[249:252, 1] = 1  # the right wheel's, across a block boundary: one onset at 0.249 s
    sat[901, 0] = 1  # 0.601 s after step 300: a new onset
    sat[2500:, 1] = 1  # 2.248 s after the right wheel's last: a new onset
    events = blocks(EventDetector(Timeline(steps=3000, control_every=1), DT), sat)
    assert [(e.wheel, round(e.t_s, 9)) for e in events] == [
        ("left", 0.1), ("right", 0.249), ("left", 0.901), ("right", 2.5)]  # fmt: skip
    assert all(e.kind == "saturation" and e.magnitude == 20.0 for e in events)


def test_the_end_events_come_from_the_summary():
    fell = end_events({"status": "fell", "t_end_s": 8.8, "max_abs_tilt_deg": 45.2, "t_converge_s": None})
    assert [(e.kind, e.t_s, e.level) for e in fell] == [("fell", 8.8, "error")]
    ok = end_events({"status": "ok", "t_end_s": 20.0, "t_converge_s": 1.55})
    assert [(e.kind, e.t_s) for e in ok] == [("converged", 1.55)]


def test_the_log_holds_the_events_at_their_times_and_reads_back(tmp_path):
    from wipmj.cli import main
    from wipmj.logs.mcaplog import read_log

    path = tmp_path / "dead.mcap"
    assert main(["run", "motor-dead", "--mcap", str(path), "--quiet", "--start-time", "2026-12-18T14:00:00+00:00"]) == 1
    log = read_log(path, topics={"/events", "/control"})
    assert log.schemas["/events"] == ("foxglove.Log", "protobuf")
    start = int(log.meta["start_time_ns"])
    assert start == 1797602400 * 10**9
    events = [from_log(m, start) for m in log.messages["/events"]]
    kinds = [e.kind for e in events]
    assert kinds[0] == "motor_fault" and math.isclose(events[0].t_s, 5.0) and kinds[-1] == "fell"
    # each saturation event is a rising edge of the /control flags the log holds
    control = log.messages["/control"]
    t = np.array([m["t"] for m in control])
    for e in (e for e in events if e.kind == "saturation"):
        wheel = "saturated_" + e.text.split()[0][0]
        i = int(np.searchsorted(t, e.t_s - 1e-9))
        assert control[i][wheel] and not any(m[wheel] for m in control[max(0, i - 500) : i])
    assert events == sorted(events, key=lambda e: e.t_s)


def test_every_fault_of_the_scenario_has_its_event_on_its_step_and_none_without():
    steps = dict(payload_at=100, kick_on=200, kick_off=300, bias_on=400, slip_on=500, slip_off=600, slip_wheel=1,
                 gyro_limit_on=700, sensor_on=800, sensor_off=900, motor_on=1000, rate_on=1100, rate_every=10,
                 excite_on=1200, excite_period=400)  # fmt: skip
    events = blocks(EventDetector(Timeline(steps=2000, control_every=1, **steps), DT), np.zeros((2000, 2)))
    kinds = ["payload", "kick", "imu_bias", "encoder_slip", "gyro_saturation", "sensor_fault", "motor_fault",
             "rate_drop", "excitation"]  # fmt: skip
    assert [e.kind for e in events] == kinds and [round(e.t_s, 9) for e in events] == [
        0.1,
        0.2,
        0.4,
        0.5,
        0.7,
        0.8,
        1.0,
        1.1,
        1.2,
    ]
    assert events[3].wheel == "right" and "100 Hz" in events[7].text
    assert blocks(EventDetector(Timeline(steps=2000, control_every=1), DT), np.zeros((2000, 2))) == []


def test_an_events_level_survives_the_log():
    from foxglove.messages import Log

    from tests.test_viewer_schemas import message_class
    from wipmj.logs.mcaplog import _log_message
    from wipmj.loop.events import Event

    schema = Log.get_schema()
    cls = message_class(type("S", (), {"data": schema.data, "name": schema.name})())
    for level in ("info", "warning", "error"):
        sent = Event(1.25, "push", "a push", level=level)
        msg = cls.FromString(_log_message(sent, 1_250_000_000))
        back = from_log({"timestamp": {"seconds": msg.timestamp.seconds, "nanos": msg.timestamp.nanos},
                         "level": msg.level, "name": msg.name, "message": msg.message})  # fmt: skip
        assert (back.t_s, back.kind, back.text, back.level) == (1.25, "push", "a push", level)
