"""The timeline: a scenario's seconds as steps, each against its definition; and the events it times."""

import math

import numpy as np
import pytest

from wipmj import scenario
from wipmj.loop import engine, records, timeline

# At dt = 1/3000 s, t_s / dt rounds below the first step at or after t_s for some t_s, above it for others.
UNDER, OVER = (13.3, 3.2, 15.268), (16.3, 18.8, 16.338)


def _is_first_step_at(k: int, t_s: float, dt: float) -> bool:
    """The definition: k dt is at or after t_s, and (k - 1) dt is before it."""
    return k * dt >= t_s and (k == 0 or (k - 1) * dt < t_s)


@pytest.mark.parametrize("dt", [1e-3, 5e-4, 1 / 3000, 1e-3 / 7])
def test_a_time_becomes_the_first_step_at_or_after_it(dt):
    rng = np.random.default_rng(3)
    times = [*UNDER, *OVER, 0.0, 5.0, 6.0, *np.round(rng.uniform(0, 20, 400), 3)]
    for t_s in times:
        assert _is_first_step_at(timeline.first_step_at(float(t_s), dt), float(t_s), dt), (t_s, dt)
    if dt == 1 / 3000:  # where rounding t_s / dt up would be wrong both ways
        assert any(math.ceil(t / dt) * dt < t for t in UNDER) and any((math.ceil(t / dt) - 1) * dt >= t for t in OVER)


def _with(tables: str) -> scenario.Scenario:
    return scenario.parse(scenario.load("paper").source_text.replace("[reference]", tables + "\n[reference]"), "t")


def test_a_fault_window_holds_on_the_steps_whose_time_lies_in_it():
    dt = 1 / 3000
    tl = timeline.build(_with('[sensor_fault]\nt_s = 16.3\nduration_s = 0.7\nmode = "zero"\n'), dt)
    inside = [k for k in range(48_000, 52_000) if timeline.within(k, tl.sensor_on, tl.sensor_off)]
    assert inside == [k for k in range(48_000, 52_000) if 16.3 <= k * dt < 16.3 + 0.7]


def test_a_push_shorter_than_a_step_still_lasts_one_step():
    tl = timeline.build(_with("[push]\nt_s = 0.01\nduration_s = 1e-5\nforce_n = 5.0\n"), 1e-3)
    assert {k: e for k in range(20) if (e := timeline.pulse(k, tl.push_on, tl.push_off, 0))} == {10: 1, 11: -1}


def test_a_control_rate_above_the_physics_rate_is_refused_and_the_physics_rate_is_not():
    timeline.check(_with("[run]\ncontrol_rate_hz = 1000.0\n"), 1e-3)
    with pytest.raises(scenario.ScenarioError, match="control_rate_hz = 1001: above the physics rate"):
        timeline.check(_with("[run]\ncontrol_rate_hz = 1001.0\n"), 1e-3)
    assert timeline.log_rate_problem(1000.0, 1e-3) == "" and timeline.log_rate_problem(2.0, 1e-3) == ""
    assert timeline.log_rate_problem(1001.0, 1e-3) == "--log-rate 1001: expected 0.001 ... 1000 Hz"


def test_a_push_and_a_kick_act_along_the_heading_and_to_its_left():
    # engine.apply_events on a MuJoCo body heading 2.0 rad: a 40 N push along it, then a 10 N lateral kick.
    tl = timeline.build(_with("[push]\nt_s = 0.0\nforce_n = 40.0\n\n[kick]\nt_s = 0.001\nforce_n = 10.0\n"), 1e-3)
    c = {**records.as_dict(records.new(records.SETTINGS)), **timeline.settings(tl), "plant": records.PLANT_MUJOCO}
    s = records.as_dict(records.new(records.STATE))
    s["yaw_prev"], s["turns"] = 2.0 - 2 * math.pi, 2 * math.pi  # the unwrapped heading is 2.0 rad
    xfrc = np.zeros((3, 6))
    mj = (0, 0, None, None, None, None, None, xfrc, np.ones(3), np.ones((3, 3)), None, None)
    engine.apply_events(0, c, s, mj)
    np.testing.assert_allclose(xfrc[c["body"], :3], [40 * math.cos(2.0), 40 * math.sin(2.0), 0.0], atol=1e-12)
    engine.apply_events(1, c, s, mj)
    left = 2.0 + math.pi / 2
    expected = [40 * math.cos(2.0) + 10 * math.cos(left), 40 * math.sin(2.0) + 10 * math.sin(left), 0.0]
    np.testing.assert_allclose(xfrc[c["body"], :3], expected, atol=1e-12)
