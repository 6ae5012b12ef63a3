"""One loop, two ways: the compiled loop (wipmj.loop.engine) and its Python source give bit-identical episodes."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from controllers.backstepping import AdaptiveBackstepping
from controllers.base import LawController, Output
from wipmj import catalog, scenario
from wipmj.loop import engine, metrics, timeline
from wipmj.loop.external import ExternalTorques
from wipmj.loop.runner import run_episode
from wipmj.robot import plants

FIELDS = ("truth", "estimate", "reference", "tau_generalized", "tau_wheels", "saturated", "estimates", "lyapunov")
EXTRAS = ("sensors", "normal_forces", "qpos", "qvel")


class _Recorder:
    """A sink that asks for the extras (sensors, contact forces, MuJoCo coordinates) every 7th step."""

    log_every = 7

    def block(self, rec, start, stop):
        pass


def _own_output(ctrl):
    """The controller as a subclass of its own class that changes nothing: the loop cannot take it for
    the built-in, so it asks its own Python output() and project() at each control tick."""
    ctrl.__class__ = type(f"Own{type(ctrl).__name__}", (type(ctrl),), {})
    return ctrl


def both(sc, controller, plant_name, own=False):
    """The episode run as Python and compiled (and, own=True, with the controller's own output())."""
    eps = []
    for name, own_output in (("python", False), ("compiled", False), ("compiled", True))[: 3 if own else 2]:
        plant = plants.make_plant(plant_name, None, sc)
        ctrl = catalog.make_controller(controller, plant.params, sc.controller)
        ctrl = _own_output(ctrl) if own_output else ctrl
        eps.append(run_episode(plant, ctrl, sc, sinks=[_Recorder()], engine=name))
    return eps


def assert_close(a, b):
    """The same episode to 1e-9 relative: the loop's built-in law against the controller's own output()
    (the same equations written twice, in engine.control and in controllers/, numpy against scalars)."""
    assert (a.status, a.n) == (b.status, b.n)
    for field in FIELDS + EXTRAS:
        x, y = getattr(a, field).astype(float), getattr(b, field).astype(float)
        assert np.array_equal(np.isnan(x), np.isnan(y)), field
        finite = ~np.isnan(x)
        np.testing.assert_allclose(y[finite], x[finite], rtol=1e-9, atol=1e-12, err_msg=field)


def assert_same(a, b):
    """Bit-identical episodes (NaN where the other has NaN), and the same summary."""
    assert (a.status, a.n) == (b.status, b.n)
    for field in FIELDS + EXTRAS:
        assert np.array_equal(getattr(a, field), getattr(b, field), equal_nan=True), field
    sa, sb = metrics.summarize(a), metrics.summarize(b)
    assert sa.keys() == sb.keys()
    for key in ("status", "converged", "t_converge_s", "saturation_fraction"):
        assert sa[key] == sb[key], key


@pytest.mark.parametrize("plant_name", plants.PLANTS)
@pytest.mark.parametrize("controller", catalog.CONTROLLERS)
def test_every_controller_on_every_plant_is_the_same_on_both_engines(controller, plant_name):
    python, compiled, own = both(scenario.replace_duration(scenario.load("paper"), 2.0), controller, plant_name, True)
    assert_same(python, compiled)
    assert_close(own, compiled)


def through_its_events(sc):
    """The scenario up to 0.5 s after its last event or fault window begins or ends, 2 s at least:
    every event and fault of it happens, on both engines."""
    tl = timeline.build(sc, 1e-3)
    marks = (tl.payload_at, tl.push_off, tl.kick_off, tl.bias_on, tl.slip_off, tl.sensor_off, tl.motor_on, tl.rate_on)
    last_s = max(2.0, max(marks) * 1e-3 + 0.5)
    return sc if tl.push_period or last_s >= sc.duration_s else scenario.replace_duration(sc, last_s)


@pytest.mark.parametrize("name", scenario.builtin_names())
def test_every_scenario_is_the_same_on_both_engines(name):
    # Every event and fault of the scenario happens (payload, push, kick at 5-8 s, faults).
    sc = through_its_events(scenario.load(name))
    for plant_name in ("mujoco", "paper") if not sc.shaped_floor else ("mujoco",):  # the analytic floor is flat
        python, compiled, own = both(
            sc, "backstepping-safe" if name == "noisy-sensors" else "backstepping", plant_name, True
        )
        assert_same(python, compiled)
        assert_close(own, compiled)


# nudge is push with a smaller force: the same stages, nothing more to compare. sliding-mode and mrac
# are LawControllers like pid-cascade (whose path through the loop is the same, with a state), mpc a
# Python controller (test_a_python_controller_runs_in_the_compiled_loop_as_in_the_python_one): all
# three are in the default run's every controller x plant comparison
MATRIX_CONTROLLERS = [c for c in catalog.CONTROLLERS if c not in ("sliding-mode", "mrac", "mpc")]


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in scenario.builtin_names() if n != "nudge"])
def test_full_matrix_scenario_controller_plant(name):
    # Every controller on every plant through every event of the scenario (the Python form runs at
    # ~12 000 steps/s: the whole matrix at full length, 5.4e6 steps, was compared once, 2026-12-17).
    sc = through_its_events(scenario.load(name))
    for controller in MATRIX_CONTROLLERS:
        for plant_name in plants.PLANTS if not sc.shaped_floor else ("mujoco",):  # the analytic floor is flat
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


def test_a_python_controller_runs_in_the_compiled_loop_as_in_the_python_one():
    # The loop asks a controller without a compiled law for its output at each control tick.
    sc = scenario.replace_duration(scenario.load("paper"), 0.2)
    assert not engine.has_compiled_law(_Custom())
    runs = [run_episode(plants.make_plant(p, None, sc), _Custom(), sc, sinks=[_Recorder()], engine=e)
            for p in ("full", "mujoco") for e in ("auto", "python")]  # fmt: skip
    assert_same(runs[0], runs[1])
    assert_same(runs[2], runs[3])
    assert runs[0].n == 200 and runs[0].status == "ok"
    np.testing.assert_allclose(
        runs[0].tau_generalized[:, 1], -200.0 * runs[0].estimate[:, 2] - 20.0 * runs[0].estimate[:, 5]
    )


class _NanState(_Custom):
    """Finite torques, but an adaptation state that turns NaN: the episode is not a success."""

    name, state_names, n_adaptive = "nan-state", ("x",), 1

    def initial_state(self):
        return np.zeros(1)

    def output(self, t, zeta, zeta_dot, ref, x):
        out = super().output(t, zeta, zeta_dot, ref, x)
        return Output(out.tau, np.array([math.nan if t >= 0.1 else 0.0]), 0.0)


@pytest.mark.parametrize("engine_name", ["compiled", "python"])
def test_a_state_that_turns_nan_ends_the_episode_diverged(engine_name):
    sc = scenario.replace_duration(scenario.load("paper"), 0.2)
    ep = run_episode(plants.make_plant("full", None, sc), _NanState(), sc, engine=engine_name)
    assert ep.status == "diverged"


class _Raises(_Custom):
    name = "raises"

    def output(self, t, zeta, zeta_dot, ref, x):
        if t >= 0.1:
            raise RuntimeError("sensor fusion lost")
        return super().output(t, zeta, zeta_dot, ref, x)


@pytest.mark.parametrize("engine_name", ["compiled", "python"])
def test_a_controller_that_raises_ends_the_episode_there_with_the_reason(engine_name):
    sc = scenario.replace_duration(scenario.load("paper"), 0.3)
    ep = run_episode(plants.make_plant("full", None, sc), _Raises(), sc, engine=engine_name)
    assert (ep.status, ep.n) == ("error", 100) and ep.t_end_s == pytest.approx(0.1)
    import inspect

    lines, first = inspect.getsourcelines(_Raises.output)
    line = first + next(i for i, text in enumerate(lines) if "raise RuntimeError" in text)
    assert ep.error == f"raises at t = 0.100 s: RuntimeError: sensor fusion lost ({__file__}:{line})"  # the user's line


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
    for label, engine_name in (("builtin", "auto"), ("compiled", "compiled"), ("python", "python")):
        plant = plants.make_plant("mujoco", None, sc)
        ctrl = _builtin(name, plant)
        if label != "builtin":
            ctrl.__class__ = _softer(type(ctrl))
        runs[label] = run_episode(plant, ctrl, sc, sinks=[_Recorder()], engine=engine_name)
    assert_same(runs["python"], runs["compiled"])  # the compiled loop asked the subclass's own output ...
    n = min(runs["compiled"].n, runs["builtin"].n)  # a constant external torque falls over before 0.5 s
    assert not np.allclose(runs["compiled"].tau_generalized[:n, 1], runs["builtin"].tau_generalized[:n, 1])  # not ours


def test_a_builtin_with_a_method_replaced_on_the_instance_or_inside_a_wrapper_is_not_compiled():
    p = plants.make_plant("paper", None, scenario.load("paper")).params
    ctrl = catalog.make_controller("backstepping", p, {})
    assert engine.has_compiled_law(ctrl)
    ctrl.output = lambda *args: None
    assert not engine.has_compiled_law(ctrl)
    speed = catalog.make_controller("backstepping-speed", p, {})
    assert engine.has_compiled_law(speed)
    speed.inner.__class__ = _softer(AdaptiveBackstepping)
    assert not engine.has_compiled_law(speed)


def _pi_law(p, x, x_dot, t, state, ref):
    """PD on heading, PI on tilt: x[0] integrates the tilt error (frozen under saturation)."""
    e, e_dot = state[0] - ref[0], state[3] - ref[1]
    tilt = state[2] - ref[4]
    x_dot[0] = tilt
    tau1 = p[0] * (ref[2] - 9.0 * e - 6.0 * e_dot)
    tau2 = p[1] * tilt + p[2] * state[5] + p[3] * x[0] + p[4] * ref[8]
    return tau1, tau2, tilt * tilt + e * e


class _PiLaw(LawController):
    name, state_names, n_adaptive, freeze_on_saturation = "pi-law", ("tilt_integral",), 1, True
    law = _pi_law

    def __init__(self, params, gain=1.0):
        m22g = params.m22 * params.g
        self.p = np.array([params.m11_upright, 2.0 * m22g * gain, 0.3 * m22g, 0.5 * m22g, 0.0])

    def initial_state(self):
        return np.array([0.01])

    def law_parameters(self):
        return self.p


def both_law(sc, plant_name, make=_PiLaw):
    eps = []
    for name in ("python", "compiled"):
        plant = plants.make_plant(plant_name, None, sc)
        eps.append(run_episode(plant, make(plant.params), sc, sinks=[_Recorder()], engine=name))
    return eps


def assert_identical(a, b):
    assert (a.status, a.n) == (b.status, b.n)
    for field in FIELDS + EXTRAS:
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)


@pytest.mark.parametrize("plant_name", plants.PLANTS)
def test_a_law_controller_is_bit_identical_on_both_engines(plant_name):
    # The Python engine calls the law as Python, the compiled one through its compiled form.
    a, b = both_law(scenario.replace_duration(scenario.load("paper"), 2.0), plant_name)
    assert_identical(a, b)
    assert a.status == "ok" and a.estimates[-1, 0] != 0.01  # its state was integrated
    assert np.any(a.lyapunov > 0)


@pytest.mark.parametrize("name", ["push", "rate-drop", "actuator-delay", "sensor-freeze", "motor-weak"])
def test_a_law_controller_under_events_and_faults_is_bit_identical(name):
    for plant_name in ("mujoco", "paper"):
        assert_identical(*both_law(through_its_events(scenario.load(name)), plant_name, lambda p: _PiLaw(p, gain=4.0)))


def test_the_compiled_engine_runs_the_law_it_is_given():
    # Two laws that differ in one sign give different episodes on the compiled engine: no law is
    # taken for another (the loop is compiled once and handed each law's compiled form).
    sc = scenario.replace_duration(scenario.load("paper"), 0.5)
    p = plants.make_plant("paper", None, sc).params
    runs = [run_episode(plants.make_plant("paper", None, sc), make(p), sc, engine="compiled")
            for make in (_PiLaw, _FlippedHeading, _PiLaw)]  # fmt: skip
    assert not np.array_equal(runs[0].truth[:, 0], runs[1].truth[:, 0])
    assert np.array_equal(runs[0].truth, runs[2].truth)


def _flipped_heading_law(p, x, x_dot, t, state, ref):  # _pi_law with tau1's sign flipped
    e, e_dot = state[0] - ref[0], state[3] - ref[1]
    tilt = state[2] - ref[4]
    x_dot[0] = tilt
    tau1 = -p[0] * (ref[2] - 9.0 * e - 6.0 * e_dot)
    tau2 = p[1] * tilt + p[2] * state[5] + p[3] * x[0] + p[4] * ref[8]
    return tau1, tau2, tilt * tilt + e * e


class _FlippedHeading(_PiLaw):
    law = _flipped_heading_law


def test_a_law_controller_that_overrides_output_runs_its_own_code_on_python():
    class OwnOutput(_PiLaw):
        def output(self, t, zeta, zeta_dot, ref, x):
            return super().output(t, zeta, zeta_dot, ref, x)

    p = plants.make_plant("paper", None, scenario.load("paper")).params
    assert engine.has_compiled_law(_PiLaw(p)) and not engine.has_compiled_law(OwnOutput(p))


def _not_nopython(p, x, x_dot, t, state, ref):
    return float(str(t)), 0.0, 0.0  # str() of a float: not in nopython mode


class _Uncompilable(_PiLaw):
    name = "uncompilable"
    law = _not_nopython


def test_a_law_that_does_not_compile_is_one_line_or_the_python_engine(capsys):
    sc = scenario.replace_duration(scenario.load("paper"), 0.05)
    p = plants.make_plant("paper", None, sc).params
    with pytest.raises(engine.EngineError, match=r"controller 'uncompilable': its law does not compile \(.+\)"):
        run_episode(plants.make_plant("paper", None, sc), _Uncompilable(p), sc, engine="compiled")
    ep = run_episode(plants.make_plant("paper", None, sc), _Uncompilable(p), sc, engine="auto")
    assert ep.status == "ok"
    err = capsys.readouterr().err
    assert "'uncompilable' has a law that does not compile" in err and "runs on the Python engine" in err


def test_a_plugin_law_is_compiled_once_per_process_and_anew_when_edited(tmp_path):
    # A plugin file is imported afresh for each episode: the same law maps to one compiled form;
    # an edit (tau2's sign) is another law, compiled on its own.
    from wipmj import plugins

    example = Path(__file__).resolve().parent.parent / "examples" / "pd_compiled.py"
    edited = tmp_path / "pd_edited.py"
    edited.write_text(example.read_text().replace("tau2 = p[1] *", "tau2 = -p[1] *"))
    p = plants.make_plant("paper", None, scenario.load("paper")).params
    first, again = (plugins.load(f"{example}:PdCompiled", p) for _ in range(2))
    other = plugins.load(f"{edited}:PdCompiled", p)
    assert type(first) is not type(again)  # two imports of the file
    assert engine.compile_law(first) is engine.compile_law(again)
    assert engine.compile_law(other) is not engine.compile_law(first)
    sc = scenario.replace_duration(scenario.load("paper"), 0.3)
    runs = [run_episode(plants.make_plant("paper", None, sc), c, sc, engine="compiled") for c in (first, other)]
    assert not np.array_equal(runs[0].tau_generalized[:, 1], runs[1].tau_generalized[:, 1])


def _with(tables: str, duration: float) -> scenario.Scenario:
    """The paper scenario with these TOML tables added."""
    text = scenario.load("paper").source_text.replace("[reference]", tables + "\n[reference]")
    return scenario.replace_duration(scenario.parse(text, "test"), duration)


def test_a_repeated_push_and_a_tilt_reference_are_the_same_on_both_engines():
    # No built-in scenario repeats a push or asks for a tilt other than 0: both engines must.
    sc = _with("[push]\nt_s = 0.5\nduration_s = 0.05\nforce_n = 40.0\nperiod_s = 0.4\n", 3.0)
    sc = dataclasses.replace(sc, reference={**sc.reference, "alpha_deg": 2.0})
    for plant_name in ("mujoco", "paper"):
        python, compiled = both(sc, "backstepping", plant_name)
        assert_same(python, compiled)
        assert np.all(python.reference[:, 3] == math.radians(2.0))
    # The push came back: the forward speed jumps at 0.5 s and again at 0.9, 1.3, ... s.
    v = python.truth[:, 4]
    kicks = [k for k in range(1, len(v)) if v[k] - v[k - 1] > 2 * np.median(np.abs(np.diff(v)))]
    assert any(abs(k * 1e-3 - 0.9) < 0.06 for k in kicks) and any(abs(k * 1e-3 - 1.7) < 0.06 for k in kicks)


def test_a_mujoco_reset_ends_the_episode_as_diverged_on_both_engines():
    # A body made 1e-9 times as heavy makes MuJoCo's accelerations huge: it warns and resets the
    # state (finite, so only its clock going back shows it). Both loops end the episode there.
    sc = _with("[run]\nfall_limit_deg = 1e6\n\n[payload]\nt_s = 0.4\nmass_factor = 1e-9\n", 1.0)
    python, compiled = both(sc, "backstepping", "mujoco")
    assert python.status == compiled.status == "diverged"
    assert python.t_end_s == compiled.t_end_s < 0.45
