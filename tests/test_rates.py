"""What the loop does around the controller, in both engines: the controller's rate (adaptation is an
ODE, so the estimates after a second do not depend on how often the controller runs, to first order
in the period, also after a rate drop), adaptation frozen under saturation, progress reports."""

import numpy as np
import pytest

from wipmj import catalog, scenario
from wipmj.loop.runner import run_episode
from wipmj.robot import plants

BASE = (
    'name = "r"\nduration_s = 1.0\n[initial]\ntheta_rad = -0.1\nalpha_deg = 10.0\nv_m_s = 0.05\n'
    "[reference]\ntheta_rate_rad_s = 0.4\n"
)


def estimates(text, engine):
    sc = scenario.parse(text, "r.toml")
    plant = plants.make_plant("paper")
    ep = run_episode(plant, catalog.make_controller("backstepping", plant.params), sc, engine=engine)
    return ep.estimates[-1] - ep.estimates[0], ep


@pytest.mark.parametrize("engine", ["python", "compiled"])
def test_adaptation_over_a_second_does_not_depend_on_the_control_rate(engine):
    fast, ep = estimates(BASE, engine)  # 1 kHz: every physics step
    assert np.all(np.abs(fast) > 1e-4)  # every estimate moved
    for text in (BASE + "[run]\ncontrol_rate_hz = 200.0\n", BASE + "[rate_drop]\nt_s = 0.3\ncontrol_rate_hz = 100.0\n"):
        slow, ep_slow = estimates(text, engine)
        # A controller that integrated its estimates over one physics step instead of its own
        # period would move them 5 or 10 times less; within 10 % is first-order agreement.
        np.testing.assert_allclose(slow, fast, rtol=0.1, atol=1e-6)
        assert ep_slow.status == ep.status == "ok"


@pytest.mark.parametrize("engine", ["python", "compiled"])
def test_adaptation_stops_while_a_wheel_saturates_when_asked_to(engine):
    # The paper's law with exact parameters asks 26.7 N m at t = 0 (test_validate), over the 20 N m
    # limit: with freeze_on_saturation the estimates hold still on every saturated step, and move on
    # the others; without it they move throughout.
    sc = scenario.parse(BASE.replace("1.0", "0.5", 1) + "[controller]\ninitial_fraction = 1.0\n", "r.toml")
    moved = {}
    for freeze in (True, False):
        plant = plants.make_plant("paper")
        text = sc.source_text + f"freeze_on_saturation = {'true' if freeze else 'false'}\n"
        s = scenario.parse(text, "r.toml")
        ep = run_episode(plant, catalog.make_controller("backstepping", plant.params, s.controller), s, engine=engine)
        # Row k holds the estimates after step k's update, made with step k's saturation flags.
        step = np.abs(np.diff(ep.estimates, axis=0)).max(axis=1)  # the update of step k + 1
        saturated = ep.saturated[1:].any(axis=1)
        assert saturated[:10].all() and not saturated.all()  # it starts saturated, then leaves the limit
        moved[freeze] = (step[saturated].max(), step[~saturated].max())
    assert moved[True][0] == 0.0 and moved[True][1] > 0.0
    assert moved[False][0] > 0.0


@pytest.mark.parametrize("engine", ["python", "compiled"])
def test_progress_is_reported_as_the_episode_runs_and_at_its_end(engine):
    # 2.5 s at 1 ms, no live sink: the loop reports after every 1 s block and at the end, run either
    # way; with a sink that may be live (one that does not say otherwise), after every 0.25 s block.
    sc = scenario.replace_duration(scenario.parse(BASE, "r.toml"), 2.5)
    for sinks, steps in (([], (1000, 2000, 2500)), ([_Sink()], range(250, 2501, 250))):
        calls = []
        plant = plants.make_plant("paper")
        run_episode(plant, catalog.make_controller("backstepping", plant.params), sc, engine=engine, sinks=sinks,
                    progress=lambda k, n, calls=calls: calls.append((k, n)))  # fmt: skip
        assert calls == [(k, 2500) for k in steps]


class _Sink:
    def block(self, rec, start, stop):
        pass

    def close(self, summary):
        pass


@pytest.mark.parametrize("engine", ["python", "compiled"])
def test_the_controller_runs_every_period_and_holds_its_command_in_between(engine):
    # control_rate_hz = 200 on a 1 ms step: a new command at steps 0, 5, 10, ... and none between.
    _, ep = estimates(BASE + "[run]\ncontrol_rate_hz = 200.0\n", engine)
    changes = np.flatnonzero(np.any(np.diff(ep.tau_generalized, axis=0) != 0.0, axis=1)) + 1
    assert len(changes) > 150 and np.all(changes % 5 == 0)
