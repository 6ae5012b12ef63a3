"""Episode runner: plant -> sensors -> estimator -> controller -> mixer -> plant.

Each step is recorded into a buffer of one block (BLOCK_S of simulated time); nothing is encoded
or logged inside the loop. At the end of each block the sinks get it, the running summary takes
it in, and the kept arrays copy it (as many samples as the caller asks for), then the buffer is
reused: memory does not grow with the duration. The controller runs at control_rate_hz (default:
the physics rate) with a zero-order hold in between.
"""

from __future__ import annotations

import math
import signal
import sys
import threading

import numpy as np

from controllers.base import LawController
from wipmj.episode import LAYOUT, NO_EXTRAS, Episode, record_buffers, views
from wipmj.estimator import Estimator
from wipmj.faults import Faults
from wipmj.mixer import Mixer
from wipmj.plants import MujocoPlant, Plant
from wipmj.scenario import Scenario, reference_trajectory
from wipmj.sensors import SensorModel
from wipmj.timeline import build as build_timeline
from wipmj.timeline import pulse

# The signal that interrupted the last episode of this process (SIGINT or SIGTERM; None: none did).
interrupt_signal: int | None = None


class _catch_sigint:
    """While an episode runs in the main thread, Ctrl-C sets a flag instead of raising mid-step: the
    episode ends as "interrupted" after its last complete step, its logs closed. So does SIGTERM
    where the process handles it (the CLI does, like Ctrl-C); where it has SIGTERM's default (a
    worker of a pool, a user's script) SIGTERM still ends the process."""

    def __init__(self):
        self.hit = False
        self._previous = {}
        if threading.current_thread() is threading.main_thread():
            handled = signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, signal.SIG_IGN, None)
            signals = (signal.SIGINT, signal.SIGTERM) if handled else (signal.SIGINT,)
            self._previous = {sig: signal.signal(sig, self._handler) for sig in signals}

    def _handler(self, signum, frame):
        global interrupt_signal
        self.hit = True
        interrupt_signal = signum

    def __bool__(self) -> bool:
        return self.hit

    def restore(self) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)


BLOCK_S = 0.25  # sinks receive the recorded arrays in blocks of this much simulated time
# The arrays an Episode keeps at most (every step up to this, every m-th step beyond): 2e6
# samples are ~0.5 GB (~1 GB with the sensor and MuJoCo columns a logging run records).
MAX_KEPT_SAMPLES = 2_000_000


ENGINES = ("auto", "compiled", "python")


def run_episode(
    plant: Plant, controller, scenario: Scenario, progress=None, sinks=(), engine: str = "auto",
    keep: int = MAX_KEPT_SAMPLES,
) -> Episode:  # fmt: skip
    """Run one closed-loop episode; a fall or non-finite state ends it early with that status.

    Each sink's ``block(rec, start, stop)`` gets the recorded arrays of steps [start, stop)
    (row 0 is step start) every BLOCK_S of simulated time (encoding happens there, off the
    per-step path) and once more at the end; the arrays are reused after the call. The
    summary (metrics.summarize) is computed as the episode runs; the Episode's arrays hold at
    most `keep` samples (every step if the episode has no more, else every m-th), none for
    keep=0, so memory stays constant at any duration. Ctrl-C ends the episode as "interrupted"
    after the last complete step (compiled engine: after the last complete block).

    engine: "python" runs the loop below, the readable reference; "compiled" runs the same
    steps in wipmj.engine (built-in controllers only); "auto" picks compiled when it can.
    """
    engine = _choose_engine(controller, engine)
    p = plant.params
    dt = plant.dt
    timeline = build_timeline(scenario, dt)
    n = timeline.steps
    rate = scenario.run["control_rate_hz"]
    decimation = max(1, int(round(1.0 / (rate * dt)))) if rate else 1
    faults = Faults(scenario.faults, dt)
    sensor_model = SensorModel(scenario.sensors)
    plant.reset(scenario.zeta0, scenario.zeta_dot0)
    if scenario.friction is not None:
        plant.set_friction(scenario.friction)
    # Sensors, contact forces and MuJoCo coordinates are only for logs: recorded on the steps a sink logs.
    record_every = math.gcd(*(getattr(s, "log_every", 1) for s in sinks)) if sinks else 0
    block = max(1, int(round(BLOCK_S / dt)))
    buf, extra_buf, rec = buffers = record_buffers(block, len(controller.state_names))
    collect = _Collector(buffers, sinks, dt, n, keep)
    run = _run_compiled if engine == "compiled" else _run_python
    interrupted = _catch_sigint()
    try:
        status, stop, flushed, x, error = run(
            plant, controller, scenario, timeline, p, decimation, record_every, sensor_model, faults,
            buf, extra_buf, collect, block, progress, interrupted,
        )  # fmt: skip
    finally:
        interrupted.restore()
    return _finish(plant, controller, scenario, collect, status, stop, flushed, x, dt, error)


def _choose_engine(controller, engine: str) -> str:
    """ "compiled" or "python" for this controller (EngineError if compiled is asked of one it cannot run)."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; choose from {', '.join(ENGINES)}")
    if engine == "python":
        return engine
    from wipmj import engine as compiled_engine

    if not compiled_engine.supports(controller):
        if engine == "compiled":
            raise compiled_engine.EngineError(
                f"controller {controller.name!r} cannot run compiled; use --engine python"
            )
        _note_python_engine(controller.name, "has no compiled form")
        return "python"
    if isinstance(controller, LawController):
        try:
            compiled_engine.compile_law(controller)
        except compiled_engine.LawError as exc:
            if engine == "compiled":
                raise
            _note_python_engine(controller.name, f"has a law that does not compile ({exc.reason})")
            return "python"
    return "compiled"


_noted: set[str] = set()


def _note_python_engine(name: str, why: str) -> None:
    """One line on stderr, once per controller and process, when auto falls back to the Python loop."""
    if name not in _noted:
        _noted.add(name)
        sys.stderr.write(f"wipmj: controller {name!r} {why}; it runs on the Python engine\n")


def _run_python(
    plant, controller, scenario, timeline, p, base_decimation, record_every, sensor_model, faults, buf, extra_buf,
    collect, block, progress, interrupted,
):  # fmt: skip
    """The reference loop, one physics step at a time; (status, stop, flushed, x)."""
    dt = plant.dt
    decimation = base_decimation
    fall_limit = math.radians(scenario.run["fall_limit_deg"])
    reference = reference_trajectory(scenario)
    mixer = Mixer(p.R, p.D, p.tau_max)
    estimator = Estimator(p.R, float(scenario.zeta0[0]))
    x = controller.initial_state()
    k_state = len(x)
    n_adaptive = controller.n_adaptive  # leading states that freeze under saturation (controllers.base)
    flushed = 0
    payload, push, kick, tl = scenario.payload, scenario.push, faults.kick, timeline
    n = tl.steps
    status, stop = "ok", n
    tau_cmd = (0.0, 0.0)
    wheels = (0.0, 0.0, False, False)
    lyap = 0.0
    xs = x.tolist()
    step_dt = decimation * dt
    error = ""
    for k in range(n):
        if interrupted:
            status, stop = "interrupted", k
            break
        t = k * dt
        if k == tl.payload:
            plant.scale_body_mass(payload["mass_factor"])
        edge = pulse(k, tl.push_on, tl.push_off, tl.push_period)
        if edge:
            plant.push(push["force_n"] if edge > 0 else 0.0)
        edge = pulse(k, tl.kick_on, tl.kick_off, 0)
        if edge:
            plant.push(kick["force_n"] if edge > 0 else 0.0, lateral=kick["lateral"])
        zeta, zeta_dot = plant.truth()
        if not math.isfinite(sum(zeta) + sum(zeta_dot)) or plant.unstable():
            status, stop = "diverged", k
            break
        if abs(zeta[2]) > fall_limit:
            status, stop = "fell", k
            break
        y = sensor_model.corrupt(plant.sensor_vector())
        if faults.active:
            y = faults.sensors(t, y)
            if faults.rate:
                decimation = faults.decimation(t, base_decimation)
                step_dt = decimation * dt
        zeta_hat, zeta_dot_hat = estimator.update(y)
        ref = reference(t)
        if k % decimation == 0:
            try:
                out = controller.output(t, zeta_hat, zeta_dot_hat, ref, x)
                tau_cmd, lyap = (float(out.tau[0]), float(out.tau[1])), float(out.lyapunov)
                if len(out.tau) != 2 or np.shape(out.x_dot) != np.shape(x):
                    raise ValueError(f"output tau of {len(out.tau)} values, x_dot of shape {np.shape(out.x_dot)}")
            except Exception as exc:  # a user's controller failed: the episode ends here, with the reason
                status, stop = "error", k
                error = f"{controller.name} at t = {t:.3f} s: {type(exc).__name__}: {exc}"
                break
            if not math.isfinite(tau_cmd[0] + tau_cmd[1]):  # a diverging controller
                status, stop = "diverged", k
                break
            wheels = mixer.saturate(*mixer.to_wheels(tau_cmd[0], tau_cmd[1]))
            if k_state:
                x_dot = out.x_dot
                if controller.freeze_on_saturation and (wheels[2] or wheels[3]):
                    x_dot = x_dot.copy()  # adaptation stops; other state (a command filter) goes on
                    x_dot[:n_adaptive] = 0.0
                x = controller.project(x + step_dt * x_dot)
                xs = x.tolist()
            if faults.active:
                wheels = (*faults.delayed(wheels[0], wheels[1]), wheels[2], wheels[3])
        applied = faults.motor_output(t, wheels[0], wheels[1]) if faults.motor else wheels[:2]
        th, al = ref.theta, ref.alpha
        buf[k - flushed] = (
            *zeta,
            *zeta_dot,
            *zeta_hat,
            *zeta_dot_hat,
            th[0],
            th[1],
            th[2],
            al[0],
            al[1],
            al[2],
            tau_cmd[0],
            tau_cmd[1],
            applied[0],
            applied[1],
            wheels[2],
            wheels[3],
            lyap,
            *xs,
        )
        if record_every and k % record_every == 0:
            q, qd = plant.generalized()
            extra_buf[k - flushed] = (*y, *plant.wheel_normal_forces(), *q, *qd)
        plant.step(applied[0], applied[1])
        if progress is not None and k % 1000 == 0:
            progress(k, n)
        if k + 1 - flushed >= block:
            collect.block(flushed, k + 1)
            flushed = k + 1
    if progress is not None:
        progress(n, n)
    return status, stop, flushed, x, error


def _run_compiled(
    plant, controller, scenario, timeline, p, decimation, record_every, sensor_model, faults, buf, extra_buf,
    collect, block, progress, interrupted,
):  # fmt: skip
    """The loop of run_episode in wipmj.engine, a block of BLOCK_S at a time; (status, stop, flushed, x)."""
    from wipmj import engine, model

    n = timeline.steps
    comp = engine.Compiled(plant, controller, scenario, (p.R, p.D, p.tau_max), decimation, record_every,
                           sensor_model, faults, timeline)  # fmt: skip
    status, stop, k = "ok", n, 0
    while k < n:
        if interrupted:
            status, stop = "interrupted", k
            break
        k1 = min(n, k + block)
        code, at = comp.advance(k, k1, buf, extra_buf if record_every else NO_EXTRAS)
        if code:
            status, stop = ("diverged", "fell")[code - 1], at
            break
        collect.block(k, k1)
        k = k1
        if progress is not None:
            progress(k, n)
    flushed = k
    # The plant's own bookkeeping, as the Python loop leaves it (the compiled loop moved its state in place).
    payload_done = scenario.payload and stop >= timeline.payload
    if isinstance(plant, MujocoPlant):
        st = comp.st
        plant.resume(st[engine.S_YAW_PREV], st[engine.S_TURNS], st[engine.S_S], int(st[engine.S_STEPS]))
        if payload_done:  # the compiled loop scaled the model's mass and inertia
            plant.params = model.extract_params(plant.model)
    elif payload_done:
        plant.scale_body_mass(scenario.payload["mass_factor"])
    return status, stop, flushed, comp.x, ""


class _Collector:
    """Where each recorded block goes: the sinks, the running summary, and the kept arrays (a
    copy of every m-th row of the two buffers, at most `keep` samples in all); then the buffers
    are reused."""

    def __init__(self, buffers, sinks, dt: float, n: int, keep: int):
        from wipmj.metrics import Running

        self.buf, self.extra_buf, self.rec = buffers
        self.k_state = self.buf.shape[1] - sum(w for _, w in LAYOUT)
        self.sinks = sinks
        self.running = Running(dt)
        self.every = max(1, math.ceil(n / keep)) if keep > 0 else 0
        rows = math.ceil(n / self.every) if self.every else 0
        # Allocated once (np.empty: pages are touched only as rows are written), filled block by block.
        self.kept = (np.empty((rows, self.buf.shape[1])), np.empty((rows, self.extra_buf.shape[1])))
        self.n_kept = 0

    def block(self, k0: int, k1: int) -> None:
        m = k1 - k0
        view = {name: v[:m] for name, v in self.rec.items()}
        for sink in self.sinks:
            sink.block(view, k0, k1)
        self.running.update(view, k0)
        if self.every:
            first = (-k0) % self.every
            rows = slice(self.n_kept, self.n_kept + len(range(first, m, self.every)))
            self.kept[0][rows] = self.buf[first : m : self.every]
            self.kept[1][rows] = self.extra_buf[first : m : self.every]
            self.n_kept = rows.stop

    def arrays(self) -> tuple[np.ndarray, dict]:
        """(kept step indices, kept arrays by name) of the whole episode."""
        steps = np.arange(self.n_kept, dtype=np.int64) * max(self.every, 1)
        return steps, views(self.kept[0][: self.n_kept], self.kept[1][: self.n_kept], self.k_state)


def _finish(plant, controller, scenario, collect, status, stop, flushed, x, dt, error="") -> Episode:
    """Last block to the sinks, and the Episode: the running summary and the kept arrays."""
    if stop > flushed:
        collect.block(flushed, stop)
    if status == "ok" and not np.all(np.isfinite(x)):
        status = "diverged"
    steps, arrays = collect.arrays()
    arrays["saturated"] = arrays["saturated"] > 0.5
    return Episode(
        t=steps * dt,
        **arrays,
        estimate_names=tuple(controller.state_names),
        status=status,
        t_end_s=stop * dt,
        plant=plant.name,
        controller=controller.name,
        scenario=scenario.name,
        error=error,
        steps=stop,
        running=collect.running,
    )
