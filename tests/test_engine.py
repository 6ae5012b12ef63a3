"""Two engines, one behaviour: the compiled loop (wipmj.engine) reproduces the Python reference loop."""

import math

import numpy as np
import pytest

from controllers.backstepping import AdaptiveBackstepping
from controllers.base import Output
from wipmj import catalog, engine, metrics, plants, scenario
from wipmj.external import ExternalTorques
from wipmj.runner import run_episode

FIELDS = ("truth", "estimate", "reference", "tau_generalized", "tau_wheels", "saturated", "estimates", "lyapunov")
EXTRAS = ("sensors", "normal_forces", "qpos", "qvel")


class _Recorder:
    """A sink that asks for the extras (sensors, contact forces, MuJoCo coordinates) every 7th step."""

    log_every = 7

    def block(self, rec, start, stop):
        pass


def both(sc, controller, plant_name):
    eps = []
    for name in ("python", "compiled"):
        plant = plants.make_plant(plant_name, None, sc)
        ctrl = catalog.make_controller(controller, plant.params, sc.controller)
        eps.append(run_episode(plant, ctrl, sc, sinks=[_Recorder()], engine=name))
    return eps


def assert_same(a, b):
    assert (a.status, a.n) == (b.status, b.n)
    for field in FIELDS + EXTRAS:
        x, y = getattr(a, field).astype(float), getattr(b, field).astype(float)
        assert np.array_equal(np.isnan(x), np.isnan(y)), field
        both_finite = ~np.isnan(x)
        np.testing.assert_allclose(y[both_finite], x[both_finite], rtol=1e-9, atol=1e-12, err_msg=field)
    sa, sb = metrics.summarize(a), metrics.summarize(b)
    assert sa.keys() == sb.keys()
    for key in ("status", "converged", "t_converge_s", "saturation_fraction"):
        assert sa[key] == sb[key], key


@pytest.mark.parametrize("plant_name", plants.PLANTS)
@pytest.mark.parametrize("controller", catalog.CONTROLLERS)
def test_every_controller_on_every_plant_is_the_same_on_both_engines(controller, plant_name):
    assert_same(*both(scenario.replace_duration(scenario.load("paper"), 2.0), controller, plant_name))


@pytest.mark.parametrize("name", scenario.builtin_names())
def test_every_scenario_is_the_same_on_both_engines(name):
    # Full length: every event and fault of the scenario happens (payload, push, kick at 5-8 s, faults).
    sc = scenario.load(name)
    for plant_name in ("mujoco", "paper"):
        assert_same(*both(sc, "backstepping-safe" if name == "noisy-sensors" else "backstepping", plant_name))


@pytest.mark.slow
@pytest.mark.parametrize("name", scenario.builtin_names())
def test_full_matrix_scenario_controller_plant(name):
    sc = scenario.load(name)
    for controller in catalog.CONTROLLERS:
        for plant_name in plants.PLANTS:
            assert_same(*both(sc, controller, plant_name))


class _Custom:
    """A controller the compiled engine does not know (a user's own Python)."""

    name, state_names, n_adaptive, freeze_on_saturation = "custom", (), 0, False

    def initial_state(self):
        return np.zeros(0)

    def project(self, x):
        return x

    def output(self, t, zeta, zeta_dot, ref, x):
        return Output((0.0, -200.0 * zeta[2] - 20.0 * zeta_dot[2]), np.zeros(0), 0.0)


def test_a_controller_without_compiled_form_runs_on_the_python_engine():
    sc = scenario.replace_duration(scenario.load("paper"), 0.2)
    plant = plants.make_plant("full", None, sc)
    assert not engine.supports(_Custom())
    ep = run_episode(plant, _Custom(), sc)  # auto: the Python loop
    assert ep.n == 200
    with pytest.raises(engine.EngineError, match="cannot run compiled"):
        run_episode(plant, _Custom(), sc, engine="compiled")


class _NanState(_Custom):
    """Finite torques, but an adaptation state that turns NaN: the episode is not a success."""

    name, state_names, n_adaptive = "nan-state", ("x",), 1

    def initial_state(self):
        return np.zeros(1)

    def output(self, t, zeta, zeta_dot, ref, x):
        out = super().output(t, zeta, zeta_dot, ref, x)
        return Output(out.tau, np.array([math.nan if t >= 0.1 else 0.0]), 0.0)


def test_a_state_that_turns_nan_ends_the_episode_diverged_and_the_fallback_is_noted_once(capsys):
    sc = scenario.replace_duration(scenario.load("paper"), 0.2)
    plant = plants.make_plant("full", None, sc)
    ep = run_episode(plant, _NanState(), sc)
    assert ep.status == "diverged"
    run_episode(plant, _NanState(), sc)
    err = capsys.readouterr().err
    assert err.count("controller 'nan-state' has no compiled form; it runs on the Python engine") == 1


class _Raises(_Custom):
    name = "raises"

    def output(self, t, zeta, zeta_dot, ref, x):
        if t >= 0.1:
            raise RuntimeError("sensor fusion lost")
        return super().output(t, zeta, zeta_dot, ref, x)


def test_a_controller_that_raises_ends_the_episode_there_with_the_reason():
    sc = scenario.replace_duration(scenario.load("paper"), 0.3)
    ep = run_episode(plants.make_plant("full", None, sc), _Raises(), sc)
    assert (ep.status, ep.n) == ("error", 100) and ep.t_end_s == pytest.approx(0.1)
    assert ep.error == "raises at t = 0.100 s: RuntimeError: sensor fusion lost"


def _softer(cls):
    """A user's subclass of a built-in controller: its own output() (half the tilt force, τ2 / 2)."""

    def output(self, t, zeta, zeta_dot, ref, x):
        out = cls.output(self, t, zeta, zeta_dot, ref, x)
        return Output((out.tau[0], 0.5 * out.tau[1]), out.x_dot, out.lyapunov)

    return type(f"Softer{cls.__name__}", (cls,), {"output": output})


def _builtin(name, plant):
    if name == "external":  # the Gymnasium action holder, here holding a constant torque pair
        ctrl = ExternalTorques(plant.params.R, plant.params.D)
        ctrl.torques = (1.0, 2.0)
        return ctrl
    return catalog.make_controller(name, plant.params, {})


@pytest.mark.parametrize("name", ["backstepping", "backstepping-weighted", "backstepping-speed", "lqr", "external"])
def test_a_subclass_of_a_builtin_runs_its_own_output_under_every_engine(name):
    sc = scenario.replace_duration(scenario.load("paper"), 0.5)
    runs = {}
    for label, engine_name in (("builtin", "auto"), ("auto", "auto"), ("python", "python")):
        plant = plants.make_plant("mujoco", None, sc)
        ctrl = _builtin(name, plant)
        if label != "builtin":
            ctrl.__class__ = _softer(type(ctrl))
        runs[label] = run_episode(plant, ctrl, sc, sinks=[_Recorder()], engine=engine_name)
    assert_same(runs["python"], runs["auto"])  # auto ran the subclass's own law ...
    n = min(runs["auto"].n, runs["builtin"].n)  # a constant external torque falls over before 0.5 s
    assert not np.allclose(runs["auto"].tau_generalized[:n, 1], runs["builtin"].tau_generalized[:n, 1])  # not ours
    with pytest.raises(engine.EngineError, match="cannot run compiled"):
        run_episode(plants.make_plant("mujoco", None, sc), ctrl, sc, engine="compiled")


def test_a_builtin_with_a_method_replaced_on_the_instance_or_inside_a_wrapper_is_not_compiled():
    p = plants.make_plant("paper", None, scenario.load("paper")).params
    ctrl = catalog.make_controller("backstepping", p, {})
    assert engine.supports(ctrl)
    ctrl.output = lambda *args: None
    assert not engine.supports(ctrl)
    speed = catalog.make_controller("backstepping-speed", p, {})
    assert engine.supports(speed)
    speed.inner.__class__ = _softer(AdaptiveBackstepping)
    assert not engine.supports(speed)
