"""The controller's rate: its adaptation is an ODE, so the estimates after a second do not depend on
how often the controller runs (to first order in the period), in either engine, also after a rate drop."""

import numpy as np
import pytest

from wipmj import catalog, plants, scenario
from wipmj.runner import run_episode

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
