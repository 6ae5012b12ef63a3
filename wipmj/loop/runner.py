"""Episode runner: one episode of the loop (wipmj.loop.engine), its blocks handed to the sinks.

Each step is recorded into a buffer of one block (BLOCK_S or FILE_BLOCK_S of simulated time); nothing is encoded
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
import traceback

import numpy as np

from controllers.base import LawController
from wipmj.loop.engine import (
    DIVERGED,
    FELL,
    RUNNING,
    TORQUE_DIVERGED,
    ControllerError,
    LawError,
    Loop,
    compile_law,
    has_compiled_law,
)  # fmt: skip
from wipmj.loop.episode import NO_EXTRAS, Episode, record_buffers, views
from wipmj.loop.timeline import build as build_timeline
from wipmj.robot.plants import MujocoPlant, Plant
from wipmj.robot.sensors import SensorModel
from wipmj.scenario import Scenario

# The signal that interrupted the last episode of this process (SIGINT or SIGTERM; None: none did).
interrupt_signal: int | None = None


class _catch_sigint:
    """While an episode runs in the main thread, Ctrl-C sets a flag instead of raising mid-step: the
    episode ends as "interrupted" after its last complete block, its logs closed. So does SIGTERM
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


BLOCK_S = 0.25  # sinks receive the recorded arrays in blocks of this much simulated time ...
# ... or of this much when no sink is live (a file's writer pays per block: fewer, longer ones cost
# less; a live view, or a sink that does not say it is not live, gets the shorter ones)
FILE_BLOCK_S = 1.0
# The arrays an Episode keeps at most (every step up to this, every m-th step beyond): 2e6
# samples are ~0.5 GB (~1 GB with the sensor and MuJoCo columns a logging run records).
MAX_KEPT_SAMPLES = 2_000_000


ENGINES = ("auto", "compiled", "python")


class ExtrasRecorder:
    """A sink that keeps the extras of every step (episode.EXTRAS: the sensors, the wheels' normal
    forces, MuJoCo's qpos and qvel), which the loop records only for a sink that asks (log_every)."""

    log_every = 1

    def __init__(self):
        self._blocks: list[dict] = []

    def block(self, rec, start, stop) -> None:
        self._blocks.append({name: np.array(rec[name][: stop - start]) for name in ("qpos", "qvel", "sensors")})

    def close(self, summary) -> None:
        pass

    def array(self, name: str) -> np.ndarray:
        """The episode's rows of one extra ("qpos", "qvel" or "sensors")."""
        return np.concatenate([b[name] for b in self._blocks])


def run_episode(
    plant: Plant, controller, scenario: Scenario, progress=None, sinks=(), engine: str = "auto",
    keep: int = MAX_KEPT_SAMPLES,
) -> Episode:  # fmt: skip
    """Run one closed-loop episode; a fall or non-finite state ends it early with that status.

    Each sink's ``block(rec, start, stop)`` gets the recorded arrays of steps [start, stop)
    (row 0 is step start) every BLOCK_S (FILE_BLOCK_S if no sink is live) of simulated time
    (encoding happens there, off the per-step path) and once more at the end; the arrays are reused after the call. The
    summary (metrics.summarize) is computed as the episode runs; the Episode's arrays hold at
    most `keep` samples (every step if the episode has no more, else every m-th), none for
    keep=0, so memory stays constant at any duration. Ctrl-C ends the episode as "interrupted"
    after the last complete block.

    engine: the one loop (wipmj.loop.engine) "compiled", or run as "python" from the same source (the
    readable reference); "auto" is compiled, or Python for a LawController whose law does not compile.
    """
    compiled = _choose_engine(controller, engine) == "compiled"
    dt = plant.dt
    tl = build_timeline(scenario, dt)
    plant.reset(scenario.zeta0, scenario.zeta_dot0)
    if scenario.friction is not None:
        plant.set_friction(scenario.friction)
    # Sensors, contact forces and MuJoCo coordinates are only for logs: recorded on the steps a sink logs.
    record_every = math.gcd(*(getattr(s, "log_every", 1) for s in sinks)) if sinks else 0
    live = any(getattr(s, "live", True) for s in sinks)
    block = max(1, int(round((BLOCK_S if live else FILE_BLOCK_S) / dt)))
    collect = _Collector(block, len(controller.state_names), sinks, dt, tl.steps, keep, record_every > 0)
    loop = Loop(plant, controller, scenario, tl, SensorModel(scenario.sensors), record_every, compiled)
    interrupted = _catch_sigint()
    try:
        status, stop, flushed, error = _run(loop, tl.steps, block, collect, progress, interrupted)
    finally:
        interrupted.restore()
    _hand_back(plant, loop, tl, stop)
    return _finish(plant, controller, scenario, collect, status, stop, flushed, loop.x, dt, error)


def _choose_engine(controller, engine: str) -> str:
    """ "compiled" or "python" for this controller (LawError if compiled is asked of a law that does not compile)."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; choose from {', '.join(ENGINES)}")
    if engine == "python":
        return engine
    if isinstance(controller, LawController) and has_compiled_law(controller):
        try:
            compile_law(controller)
        except LawError as exc:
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


ERROR = -1  # a Python controller's exception ended the episode


def _run(loop, n, block, collect, progress, interrupted):
    """The episode's blocks of BLOCK_S; (status, stop step, steps handed to the collector, error)."""
    status, stop, error, k, dt = "ok", n, "", 0, collect.running.dt
    while k < n:
        if interrupted:
            status, stop = "interrupted", k
            break
        k1 = min(n, k + block)
        try:
            code, at = loop.advance(k, k1, *collect.buffers(k, k1))
        except ControllerError as exc:  # a user's controller failed: the episode ends there, with the reason
            code, at, error = ERROR, exc.step, str(exc)
            collect.traceback = "".join(traceback.format_exception(exc.__cause__ or exc))
        if code == TORQUE_DIVERGED:  # diverged, and the controller's output went first: say so
            code, error = DIVERGED, f"{loop.controller.name} returned a non-finite torque at t = {at * dt:.3f} s"
        if code != RUNNING:
            status, stop = {DIVERGED: "diverged", FELL: "fell", ERROR: "error"}[code], at
            break
        collect.block(k, k1)
        k = k1
        if progress is not None:
            progress(k, n)
    return status, stop, k, error


def _hand_back(plant, loop, tl, stop) -> None:
    """The plant's own bookkeeping, as the loop leaves it (it moved the plant's state in place)."""
    from wipmj.robot import model

    payload_done = 0 <= tl.payload_at <= stop
    if isinstance(plant, MujocoPlant):
        plant.resume(*loop.plant_bookkeeping())
        if payload_done:  # the loop scaled the model's mass and inertia
            plant.params = model.extract_params(plant.model)
    elif payload_done:
        plant.scale_body_mass(tl.payload_factor)


class _Collector:
    """Where each recorded block goes: the sinks, the running summary, and the kept arrays (every
    m-th row, at most `keep` samples in all). With every row kept (m = 1, any episode of up to
    `keep` steps) the loop records straight into the kept arrays, block by block; otherwise into
    one block's buffers, reused, from which every m-th row is copied."""

    def __init__(self, block: int, k_state: int, sinks, dt: float, n: int, keep: int, record_extras: bool):
        from wipmj.loop.metrics import Running

        self.k_state, self.sinks, self.record_extras = k_state, sinks, record_extras
        self.running = Running(dt)
        self.every = max(1, math.ceil(n / keep)) if keep > 0 else 0
        rows = math.ceil(n / self.every) if self.every else 0
        self.in_place = self.every == 1
        self.buf, self.extra_buf, self.rec = record_buffers(0 if self.in_place else block, k_state)
        # Allocated once, filled block by block: np.empty touches pages only as rows are written (the
        # loop writes every column of its rows); the extras are NaN where nothing records them.
        self.kept = (np.empty((rows, self.buf.shape[1])), np.full((rows, self.extra_buf.shape[1]), np.nan))
        self.n_kept = 0
        self.traceback = ""  # a Python controller's exception, formatted (status "error")

    def buffers(self, k0: int, k1: int) -> tuple[np.ndarray, np.ndarray]:
        """Where the loop records steps k0 .. k1-1 (row 0 is step k0): the row buffer and the extras'."""
        if self.in_place:
            buf, extra = self.kept[0][k0:k1], self.kept[1][k0:k1]
        else:
            buf, extra = self.buf, self.extra_buf
        return buf, extra if self.record_extras else NO_EXTRAS

    def block(self, k0: int, k1: int) -> None:
        m = k1 - k0
        if self.in_place:
            view = views(self.kept[0][k0:k1], self.kept[1][k0:k1], self.k_state)
        else:
            view = {name: v[:m] for name, v in self.rec.items()}
        for sink in self.sinks:
            sink.block(view, k0, k1)
        self.running.update(view, k0)
        if self.in_place:
            self.n_kept = k1
        elif self.every:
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
        error_traceback=collect.traceback,
        steps=stop,
        running=collect.running,
        randomised=dict(scenario.drawn),
    )
