"""The compiled engine: runner.run_episode's loop in numba nopython code, block by block.

The maths is not written here: the laws (controllers/laws.py), the estimator, sensor noise,
faults, mixer and the analytic RK4 (wipmj/*.py) are the same functions the Python engine
calls, compiled.  This module only orchestrates one physics step after another in the same
order as runner.run_episode (tests/test_engine.py: same trajectories), and calls MuJoCo's
mj_step2/mj_step1 from compiled code as external C symbols (../shared/PERF-NOTES.md), so the
compiled functions are cached on disk.  Between blocks of BLOCK_S simulated seconds control
returns to Python: sinks get their block, progress is reported, Ctrl-C is honoured.
"""

from __future__ import annotations

import ctypes
import glob
import math
import os
import sys

import mujoco
import numba
import numpy as np
from llvmlite import binding as llvm
from numba import types

from controllers import laws
from controllers.backstepping import AdaptiveBackstepping
from controllers.base import LawController
from controllers.lqr import Lqr
from controllers.speed_loop import SpeedLoop
from wipmj import analytic, estimator, faults, mixer, rolling, sensors, timeline
from wipmj.external import ExternalTorques
from wipmj.sensors import SIZE as SENSOR_SIZE


def _load_mujoco() -> None:
    path = os.path.join(os.path.dirname(mujoco.__file__), f"libmujoco.so.{mujoco.__version__}")
    if not os.path.exists(path):
        path = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")))[0]
    llvm.load_library_permanently(path)


_load_mujoco()
_STEP_SIG = types.void(types.voidptr, types.voidptr)
mj_step1 = types.ExternalFunction("mj_step1", _STEP_SIG)
mj_step2 = types.ExternalFunction("mj_step2", _STEP_SIG)

_paper_law = numba.njit(cache=True)(laws.paper_law)
_weighted_law = numba.njit(cache=True)(laws.weighted_law)
_full_law = numba.njit(cache=True)(laws.full_law)
_lyapunov = numba.njit(cache=True)(laws.lyapunov)
_lqr_law = numba.njit(cache=True)(laws.lqr_law)
_speed_filter = numba.njit(cache=True)(laws.speed_filter)

# Integer and float settings of an episode (indices into ip / fp).
(I_PLANT, I_CTRL, I_LAW, I_SPEED, I_KSTATE, I_NADAPT, I_NHEAD, I_BOUNDS, I_FREEZE, I_ADAPT, I_IM11, I_IW) = range(12)
(I_KPAY, I_KPUSH_ON, I_KPUSH_OFF, I_KKICK_ON, I_KKICK_OFF, I_KICK_LAT, I_SENS_MODE, I_BIAS, I_MOTOR) = range(12, 21)
(I_MOTOR_LEFT, I_DELAY, I_RATE, I_BASE_DEC, I_IDEAL, I_COUNTS, I_RECORD_EVERY, I_BODY, I_ROOT_Q, I_ROOT_V) = range(
    21, 31
)
I_WHEEL_Q, I_WHEEL_V, I_WHEEL_B, I_ACT = 31, 33, 35, 37  # pairs
I_KPUSH_PERIOD = 39
I_SLIP, I_SLIP_WHEEL = 40, 41
N_IP = 42
(F_DT, F_R, F_D, F_TAUMAX, F_FALL, F_TH0, F_THRATE, F_ALD, F_VD, F_C1, F_C2, F_C3, F_C4, F_LEAK, F_RADIUS) = range(15)
(F_M11_0, F_K, F_A, F_ML, F_KV, F_WF, F_AMAX, F_LQR_M11, F_KP, F_KD, F_PAY, F_PUSH_F, F_KICK_F) = range(15, 28)
(F_SENS_T, F_SENS_DUR, F_BIAS_T, F_BIAS_G, F_BIAS_P, F_MOTOR_T, F_MOTOR_F, F_RATE_T, F_RATE_HZ) = range(28, 37)
(F_GB, F_GN, F_PB, F_PN, F_EN) = range(37, 42)
F_SLIP_T, F_SLIP_DUR = 42, 43
N_FP = 44
PLANT_MUJOCO, PLANT_FULL, PLANT_PAPER = 0, 1, 2
CTRL_BACKSTEPPING, CTRL_LQR, CTRL_EXTERNAL, CTRL_LAW = 0, 1, 2, 3
LAW_CODES = {"paper": 0, "weighted": 1, "full": 2}
# Loop state between blocks (st).
(S_YAW_PREV, S_TURNS, S_S, S_V, S_EST_YAW, S_EST_TURNS, S_OFF_PHI, S_OFF_ALPHA, S_EST_INIT, S_TAU1, S_TAU2) = range(11)
(S_WL, S_WR, S_SATL, S_SATR, S_LYAP, S_DEC, S_STEPDT, S_STEPS, S_HELD, S_FX0, S_FY0, S_FX1, S_FY1) = range(11, 24)
(S_FORCE, S_LAT, S_QCOUNT, S_QHEAD, S_EXT_L, S_EXT_R) = range(24, 30)
N_ST = 30


# A LawController's law, compiled (controllers/base.py): the loop calls it through a function pointer
# of this one type, so the loop is compiled once for every such law (and once with law_fn None, the
# branch pruned, for the built-ins: typing a function pointer argument costs ~10 us per call).
LAW_SIGNATURE = types.UniTuple(types.float64, 3)(
    types.float64[::1], types.float64[::1], types.float64[::1], types.float64, types.float64[::1], types.float64[::1]
)


_compiled_laws: dict = {}  # _law_key -> compiled form: compiled once per process, never cached on disk


def _law_key(law):
    """What a law's compiled form depends on: its code and file, and the numbers and strings it reads
    from its module. A plugin file is imported afresh for each episode, so the function object is new
    each time while this stays the same (and changes with an edit of the law)."""
    scope = law.__globals__
    constants = tuple(
        (name, repr(scope[name])) for name in law.__code__.co_names
        if isinstance(scope.get(name), (bool, int, float, str))
    )  # fmt: skip
    return law.__code__, law.__code__.co_filename, constants


def compile_law(controller):
    """The compiled form of a LawController's law; EngineError naming the controller and numba's first
    line if it does not compile in nopython mode with LAW_SIGNATURE."""
    law = type(controller).law
    key = _law_key(law)
    if key not in _compiled_laws:
        try:
            _compiled_laws[key] = numba.cfunc(LAW_SIGNATURE)(law)
        except Exception as exc:  # noqa: BLE001 - numba raises TypingError, UnsupportedError, NotImplementedError ...
            lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
            said = [line for line in lines if not line.startswith("Failed in ")]  # past numba's pipeline header
            first = (said or lines or [type(exc).__name__])[0]
            raise LawError(controller.name, first) from None
    return _compiled_laws[key]


# What the compiled loop does in a controller's place: a controller that brings its own runs on Python.
_REPLACED_METHODS = ("output", "initial_state", "project")


def _exactly(controller, types: tuple) -> bool:
    """Exactly one of these built-in types (not a subclass), no replaced method set on the instance."""
    return type(controller) in types and not any(name in vars(controller) for name in _REPLACED_METHODS)


def supports(controller) -> bool:
    """True for the built-in controllers whose law the compiled loop implements (exactly: a subclass,
    a wrapper or a lookalike may change any of it, so it runs its own code on the Python engine),
    and for a LawController that keeps LawController's output and project (the loop runs its law)."""
    if isinstance(controller, LawController):
        return callable(type(controller).law) and all(
            getattr(type(controller), name) is getattr(LawController, name) and name not in vars(controller)
            for name in ("output", "project")
        )
    if type(controller) is SpeedLoop:
        return _exactly(controller, (SpeedLoop,)) and _exactly(controller.inner, (AdaptiveBackstepping,))
    return _exactly(controller, (AdaptiveBackstepping, Lqr, ExternalTorques))


class EngineError(ValueError):
    """A controller or plant the compiled engine cannot run."""


class LawError(EngineError):
    """A LawController's law that numba cannot compile; `reason` is numba's first line."""

    def __init__(self, name: str, reason: str):
        super().__init__(f"controller {name!r}: its law does not compile ({reason})")
        self.reason = reason


_TIME_OFFSET = None


def _time_view(data: mujoco.MjData) -> np.ndarray:
    """A one-element array aliasing MjData.time (the compiled loop reads MuJoCo's reset from it).

    The struct's layout is not exposed to Python: with a distinctive value in data.time, the
    struct is read in 512-byte steps from its start until the field is found (it is followed by
    the struct's pointers, so nothing past the struct is read); a second value confirms it.
    """
    global _TIME_OFFSET
    if _TIME_OFFSET is not None:
        return np.ctypeslib.as_array((ctypes.c_double * 1).from_address(data._address + _TIME_OFFSET))
    marker, check, chunk = 1234.5678125, 8765.4321875, 512
    saved = data.time
    data.time = marker
    for start in range(0, 1 << 22, chunk):
        words = np.frombuffer(ctypes.string_at(data._address + start, chunk), np.float64)
        hits = np.flatnonzero(words == marker)
        if len(hits):
            address = data._address + start + 8 * int(hits[0])
            view = np.ctypeslib.as_array((ctypes.c_double * 1).from_address(address))
            data.time = check
            if view[0] == check:
                data.time = saved
                _TIME_OFFSET = address - data._address  # the same for every MjData of this MuJoCo
                return view
            data.time = marker
    data.time = saved
    raise EngineError("cannot locate MjData.time in memory")


@numba.njit(cache=True, nogil=True)  # nogil: batch.run_batch runs episodes on threads
def _block(
    k0, k1, ip, fp, st, x, gains, x0, floor, inertia, true_state, lqr_k, lqr_p, y, held, slip, normals, queue,
    buf, extra, madr, dadr, qpos, qvel, ctrl, sd, cols, xfrc, body_mass, body_inertia, cfrc, sim_time,
    ax, axy, prm, prm_after, law_fn, law_p, law_x_dot, law_state, law_ref,
):  # fmt: skip
    """Steps k0 .. k1-1; returns (status, stop): status 0 running/ok, 1 diverged, 2 fell (stop = that step)."""
    dt, R, D = fp[F_DT], fp[F_R], fp[F_D]
    plant = ip[I_PLANT]
    full = plant == PLANT_FULL
    k_state = ip[I_KSTATE]
    th_ref = np.zeros(4)
    al_ref = np.zeros(4)
    inner_al = np.zeros(4)
    x_dot = np.zeros(max(k_state, 1))
    ideal = np.zeros(SENSOR_SIZE)
    for k in range(k0, k1):
        t = k * dt
        # Scenario events (runner.run_episode's order): payload, push, kick.
        if k == ip[I_KPAY]:
            if plant == PLANT_MUJOCO:
                b = ip[I_BODY]
                body_mass[b] *= fp[F_PAY]
                for j in range(3):
                    body_inertia[b, j] *= fp[F_PAY]
        for which in range(2):
            if which == 0:
                edge = timeline.pulse(k, ip[I_KPUSH_ON], ip[I_KPUSH_OFF], ip[I_KPUSH_PERIOD])
            else:
                edge = timeline.pulse(k, ip[I_KKICK_ON], ip[I_KKICK_OFF], 0)
            if edge == 0:
                continue
            force = (fp[F_PUSH_F] if which == 0 else fp[F_KICK_F]) if edge > 0 else 0.0
            lateral = which == 1 and ip[I_KICK_LAT] == 1
            if plant == PLANT_MUJOCO:
                heading = (st[S_YAW_PREV] + st[S_TURNS]) + (math.pi / 2 if lateral else 0.0)
                slot = S_FX1 if lateral else S_FX0
                st[slot], st[slot + 1] = force * math.cos(heading), force * math.sin(heading)
                xfrc[ip[I_BODY], 0] = st[S_FX0] + st[S_FX1]
                xfrc[ip[I_BODY], 1] = st[S_FY0] + st[S_FY1]
                xfrc[ip[I_BODY], 2] = 0.0
            elif lateral:
                st[S_LAT] = force
            else:
                st[S_FORCE] = force
        # Truth, and the end of the episode.
        if plant == PLANT_MUJOCO:
            zeta0, zeta1, zeta2 = st[S_YAW_PREV] + st[S_TURNS], st[S_S], _pitch(qpos, ip[I_ROOT_Q])
            rv = ip[I_ROOT_V]
            zd0 = -math.sin(zeta2) * qvel[rv + 3] + math.cos(zeta2) * qvel[rv + 5]
            zd1, zd2 = st[S_V], qvel[rv + 4]
        else:
            zeta0, zeta1, zeta2, zd0, zd1, zd2 = ax[0], ax[1], ax[2], ax[3], ax[4], ax[5]
        total = 0.0 + zeta0 + zeta1 + zeta2 + zd0 + zd1 + zd2
        unstable = plant == PLANT_MUJOCO and sim_time[0] < (st[S_STEPS] - 0.5) * dt
        if not math.isfinite(total) or unstable:
            return 1, k
        if abs(zeta2) > fp[F_FALL]:
            return 2, k
        # Sensors, noise, faults.
        if plant == PLANT_MUJOCO:
            for j in range(SENSOR_SIZE):
                y[j] = sd[cols[j]]
        else:
            analytic.rolling_sensors(R, D, ax, y)
        if ip[I_IDEAL] == 0:
            sensors.corrupt(
                y, normals[k - k0], fp[F_GB], fp[F_GN], fp[F_PB], fp[F_PN], ip[I_COUNTS], fp[F_EN]
            )  # fmt: skip
        if ip[I_BIAS] == 1 and t >= fp[F_BIAS_T]:
            faults.imu_bias(y, fp[F_BIAS_G], fp[F_BIAS_P])
        if ip[I_SLIP] == 1:
            faults.encoder_slip(y, ip[I_SLIP_WHEEL], fp[F_SLIP_T] <= t < fp[F_SLIP_T] + fp[F_SLIP_DUR], slip)
        mode = ip[I_SENS_MODE]
        if mode != 0 and fp[F_SENS_T] <= t < fp[F_SENS_T] + fp[F_SENS_DUR]:
            if mode == 2:
                faults.dropout(y)
            else:
                if st[S_HELD] == 0.0:
                    held[:] = y
                    st[S_HELD] = 1.0
                y[:] = held
        if ip[I_RATE] == 1:
            dec = faults.control_decimation(fp[F_RATE_HZ], dt, ip[I_BASE_DEC]) if t >= fp[F_RATE_T] else ip[I_BASE_DEC]
            st[S_DEC] = dec
            st[S_STEPDT] = dec * dt
        # Estimator.
        if st[S_EST_INIT] == 0.0:
            wrapped, a0 = rolling.yaw_pitch(y[3:7])
            st[S_OFF_PHI], st[S_OFF_ALPHA] = 0.5 * (y[7] + y[8]), a0
            st[S_EST_YAW] = wrapped
            st[S_EST_TURNS] = estimator.nearest_turn(wrapped, fp[F_TH0]) - wrapped
            st[S_EST_INIT] = 1.0
        wrapped, s_hat, a_hat, om_hat, v_hat, ad_hat = estimator.estimate(R, y, st[S_OFF_PHI], st[S_OFF_ALPHA])
        st[S_EST_TURNS] = rolling.unwrap(st[S_EST_YAW], st[S_EST_TURNS], wrapped)
        st[S_EST_YAW] = wrapped
        th_hat = wrapped + st[S_EST_TURNS]
        # Reference (controllers.reference.RampHeading).
        th_ref[0], th_ref[1], th_ref[2], th_ref[3] = fp[F_TH0] + fp[F_THRATE] * t, fp[F_THRATE], 0.0, 0.0
        al_ref[0] = fp[F_ALD]
        dec = int(st[S_DEC])
        if k % dec == 0:
            if ip[I_CTRL] == CTRL_EXTERNAL:  # wheel torques set from outside (wipmj/external.py)
                tau1, tau2 = mixer.to_generalized(R, D, st[S_EXT_L], st[S_EXT_R])
                lyap = 0.0
            elif ip[I_CTRL] == CTRL_LAW and law_fn is not None:  # LawController.output's arguments, then its law
                law_state[0], law_state[1], law_state[2] = th_hat, s_hat, a_hat
                law_state[3], law_state[4], law_state[5] = om_hat, v_hat, ad_hat
                for j in range(4):
                    law_ref[j], law_ref[4 + j] = th_ref[j], al_ref[j]
                law_ref[8] = fp[F_VD]
                law_x_dot[:] = 0.0
                tau1, tau2, lyap = law_fn(law_p, x, law_x_dot, t, law_state, law_ref)
                for j in range(k_state):
                    x_dot[j] = law_x_dot[j]
            elif ip[I_CTRL] == CTRL_LQR:
                tau1, tau2, lyap = _lqr_law(
                    lqr_k, lqr_p, fp[F_LQR_M11], fp[F_KP], fp[F_KD], th_hat, om_hat, v_hat, a_hat, ad_hat,
                    th_ref, al_ref, fp[F_VD],
                )  # fmt: skip
            else:
                n_in = ip[I_NADAPT]
                if ip[I_SPEED] == 1:
                    fa, fad, fadd = _speed_filter(
                        fp[F_KV], fp[F_WF], fp[F_AMAX], fp[F_VD], v_hat, x[n_in], x[n_in + 1], x[n_in + 2]
                    )  # fmt: skip
                    inner_al[0], inner_al[1], inner_al[2], inner_al[3] = x[n_in], x[n_in + 1], x[n_in + 2], fadd
                    x_dot[n_in], x_dot[n_in + 1], x_dot[n_in + 2] = fa, fad, fadd
                else:
                    inner_al[:] = al_ref
                sa, ca = math.sin(a_hat), math.cos(a_hat)
                law = ip[I_LAW]
                if law == 0:
                    tau1, tau2, xd8, z = _paper_law(
                        fp[F_C1], fp[F_C2], fp[F_C3], fp[F_C4], gains, th_hat, om_hat, v_hat, a_hat, ad_hat,
                        sa, ca, th_ref, inner_al, x,
                    )  # fmt: skip
                    for j in range(8):
                        x_dot[j] = xd8[j]
                elif law == 1:
                    tau1, tau2, xd8, z = _weighted_law(
                        fp[F_C1], fp[F_C2], fp[F_C3], fp[F_C4], gains, th_hat, om_hat, v_hat, a_hat, ad_hat,
                        sa, ca, th_ref, inner_al, x,
                    )  # fmt: skip
                    for j in range(8):
                        x_dot[j] = xd8[j]
                else:
                    tau1, tau2, xd13, z = _full_law(
                        fp[F_C1], fp[F_C2], fp[F_C3], fp[F_C4], gains, th_hat, om_hat, v_hat, a_hat, ad_hat,
                        sa, ca, th_ref, inner_al, x, fp[F_RADIUS],
                    )  # fmt: skip
                    for j in range(13):
                        x_dot[j] = xd13[j]
                if fp[F_LEAK] != 0.0 and ip[I_ADAPT] == 1:
                    for j in range(n_in):
                        x_dot[j] -= fp[F_LEAK] * (x[j] - x0[j])
                m11 = fp[F_M11_0] + fp[F_K] * np.sin(a_hat) ** 2
                if law == 2:
                    w = true_state[4] / np.cos(a_hat) - true_state[5] * np.cos(a_hat)
                else:
                    w = fp[F_A] / (fp[F_ML] * np.cos(a_hat)) - fp[F_ML] * np.cos(a_hat)
                vh, vt = _lyapunov(
                    law == 0, z[0], z[1], z[2], z[3], x[:n_in], true_state, gains, ip[I_NHEAD], m11, w,
                    ip[I_IM11], ip[I_IW],
                )  # fmt: skip
                lyap = 0.0 + vh + vt
            if not math.isfinite(tau1 + tau2):
                return 1, k
            st[S_TAU1], st[S_TAU2], st[S_LYAP] = tau1, tau2, lyap
            wl, wr = mixer.to_wheels(R, D, tau1, tau2)
            if ip[I_CTRL] == CTRL_EXTERNAL:  # exactly the torques given, not their round trip through tau1, tau2
                wl, wr = st[S_EXT_L], st[S_EXT_R]
            wl, wr, sl, sr = mixer.saturate(fp[F_TAUMAX], wl, wr)
            if k_state:
                if ip[I_FREEZE] == 1 and (sl or sr):
                    for j in range(ip[I_NADAPT]):
                        x_dot[j] = 0.0
                for j in range(k_state):
                    x[j] = x[j] + st[S_STEPDT] * x_dot[j]
                n_in = ip[I_NADAPT]
                if ip[I_LAW] == 2 and ip[I_CTRL] == CTRL_BACKSTEPPING:
                    x[n_in - 1] = max(x[n_in - 1], 0.0)
                if ip[I_BOUNDS] == 1:
                    for j in inertia:
                        x[j] = max(x[j], floor[j])
            if ip[I_DELAY] > 0:  # the command of `periods` control updates ago, zero before there is one
                periods = ip[I_DELAY]
                slot = int(st[S_QHEAD])
                queue[slot, 0], queue[slot, 1] = wl, wr
                st[S_QHEAD] = (slot + 1) % (periods + 1)
                st[S_QCOUNT] = min(st[S_QCOUNT] + 1, periods + 1)
                if st[S_QCOUNT] > periods:
                    oldest = int(st[S_QHEAD]) % (periods + 1)
                    wl, wr = queue[oldest, 0], queue[oldest, 1]
                else:
                    wl, wr = 0.0, 0.0
            st[S_WL], st[S_WR], st[S_SATL], st[S_SATR] = wl, wr, sl, sr
        applied_l, applied_r = st[S_WL], st[S_WR]
        if ip[I_MOTOR] == 1 and t >= fp[F_MOTOR_T]:
            applied_l, applied_r = faults.motor_output(ip[I_MOTOR_LEFT] == 1, fp[F_MOTOR_F], applied_l, applied_r)
        # Record (runner.run_episode's row layout).
        row = buf[k - k0]  # the buffers hold one block
        row[0], row[1], row[2], row[3], row[4], row[5] = zeta0, zeta1, zeta2, zd0, zd1, zd2
        row[6], row[7], row[8], row[9], row[10], row[11] = th_hat, s_hat, a_hat, om_hat, v_hat, ad_hat
        row[12], row[13], row[14], row[15], row[16], row[17] = th_ref[0], th_ref[1], th_ref[2], al_ref[0], 0.0, 0.0
        row[18], row[19], row[20], row[21] = st[S_TAU1], st[S_TAU2], applied_l, applied_r
        row[22], row[23], row[24] = st[S_SATL], st[S_SATR], st[S_LYAP]
        for j in range(k_state):
            row[25 + j] = x[j]
        every = ip[I_RECORD_EVERY]
        if every and k % every == 0:
            e = extra[k - k0]
            for j in range(SENSOR_SIZE):
                e[j] = y[j]
            if plant == PLANT_MUJOCO:
                rq = ip[I_ROOT_Q]
                e[14], e[15] = cfrc[ip[I_WHEEL_B], 5], cfrc[ip[I_WHEEL_B + 1], 5]
                for j in range(7):
                    e[16 + j] = qpos[rq + j]
                e[23], e[24] = qpos[ip[I_WHEEL_Q]], qpos[ip[I_WHEEL_Q + 1]]
                for j in range(6):
                    e[25 + j] = qvel[ip[I_ROOT_V] + j]
                e[31], e[32] = qvel[ip[I_WHEEL_V]], qvel[ip[I_WHEEL_V + 1]]
            else:  # AnalyticPlant.generalized: the MuJoCo coordinates of the ideal rolling state
                analytic.rolling_sensors(R, D, ax, ideal)
                e[14], e[15] = np.nan, np.nan
                e[16], e[17], e[18] = axy[0], axy[1], R
                for j in range(4):
                    e[19 + j] = ideal[3 + j]
                e[23], e[24] = ideal[7], ideal[8]
                e[25], e[26], e[27] = ax[4] * math.cos(ax[0]), ax[4] * math.sin(ax[0]), 0.0
                for j in range(3):
                    e[28 + j] = ideal[j]
                e[31], e[32] = ideal[9], ideal[10]
        # Step the plant.
        if plant == PLANT_MUJOCO:
            v0 = st[S_V]
            ctrl[ip[I_ACT]] = applied_l
            ctrl[ip[I_ACT + 1]] = applied_r
            mj_step2(madr, dadr)
            mj_step1(madr, dadr)
            st[S_STEPS] += 1.0
            rq, rv = ip[I_ROOT_Q], ip[I_ROOT_V]
            wrapped, alpha = rolling.yaw_pitch(qpos[rq + 3 : rq + 7])
            v = math.cos(wrapped) * qvel[rv] + math.sin(wrapped) * qvel[rv + 1]
            st[S_S] += 0.5 * (v0 + v) * dt
            st[S_V] = v
            st[S_TURNS] = rolling.unwrap(st[S_YAW_PREV], st[S_TURNS], wrapped)
            st[S_YAW_PREV] = wrapped
        else:
            old = ax.copy()
            coefficients = prm_after if 0 <= ip[I_KPAY] <= k else prm  # the payload event, from its step on
            new = analytic.rk4_step(full, coefficients, old, applied_l, applied_r, st[S_FORCE], st[S_LAT], dt)
            ax[:] = new
            for state in (old, new):
                axy[0] += 0.5 * dt * state[4] * math.cos(state[0])
                axy[1] += 0.5 * dt * state[4] * math.sin(state[0])
    return 0, k1


@numba.njit(cache=True)
def _pitch(qpos, rq):
    return rolling.yaw_pitch(qpos[rq + 3 : rq + 7])[1]


_announced = False


def _announce_compilation() -> None:
    """Say once per process, on stderr, when the engine is compiled rather than loaded from the cache."""
    global _announced
    cache = os.environ.get("NUMBA_CACHE_DIR", "")
    if not _announced and not glob.glob(os.path.join(cache, "**", "engine*_block*.nbi"), recursive=True):
        sys.stderr.write("wipmj: compiling the simulation engine (once after install or upgrade, ~10 s) ...\n")
        sys.stderr.flush()
    _announced = True


class Compiled:
    """One episode's settings and state for the compiled loop (built by runner.run_episode)."""

    def __init__(
        self, plant, controller, scenario, mixer_params, decimation, record_every, sensor_model, fault_set, events
    ):
        from wipmj import plants

        _announce_compilation()

        if not supports(controller):
            raise EngineError(f"controller {controller.name!r} has no compiled form (use --engine python)")
        p = plant.params
        ip, fp, st = np.zeros(N_IP, np.int64), np.zeros(N_FP), np.zeros(N_ST)
        fp[F_DT], (fp[F_R], fp[F_D], fp[F_TAUMAX]) = plant.dt, mixer_params
        fp[F_FALL] = math.radians(scenario.run["fall_limit_deg"])
        ref = scenario.reference
        fp[F_TH0], fp[F_THRATE] = ref["theta0_rad"], ref["theta_rate_rad_s"]
        fp[F_ALD], fp[F_VD] = math.radians(ref["alpha_deg"]), ref["v_d_m_s"]
        ip[I_BASE_DEC] = decimation
        st[S_DEC], st[S_STEPDT] = decimation, decimation * plant.dt
        ip[I_RECORD_EVERY] = record_every
        self.x = np.ascontiguousarray(controller.initial_state(), dtype=np.float64)
        ip[I_KSTATE] = len(self.x)
        inner = controller.inner if isinstance(controller, SpeedLoop) else controller
        self.lqr_k, self.lqr_p = np.zeros(3), np.zeros((3, 3))
        self.gains = self.x0 = self.floor = self.true_state = np.zeros(1)
        self.inertia = np.zeros(0, np.int64)
        self.law = (None, np.zeros(0), np.zeros(0), np.zeros(6), np.zeros(9))  # law, p, x_dot, state, ref
        if isinstance(inner, LawController):
            ip[I_CTRL] = CTRL_LAW
            ip[I_NADAPT], ip[I_FREEZE] = controller.n_adaptive, controller.freeze_on_saturation
            p_law = np.ascontiguousarray(controller.law_parameters(), dtype=np.float64)
            self.law = (compile_law(controller), p_law, np.zeros(len(self.x)), np.zeros(6), np.zeros(9))
        elif isinstance(inner, ExternalTorques):
            ip[I_CTRL] = CTRL_EXTERNAL
        elif isinstance(inner, Lqr):
            ip[I_CTRL] = CTRL_LQR
            self.lqr_k, self.lqr_p = inner.K.copy(), inner.P.copy()
            fp[F_LQR_M11], fp[F_KP], fp[F_KD] = inner.m11, inner.config.kp_heading, inner.config.kd_heading
        else:
            cfg = inner.config
            ip[I_LAW] = LAW_CODES[cfg.law]
            ip[I_NADAPT], ip[I_NHEAD] = inner.n_adaptive, inner.n_heading
            ip[I_BOUNDS], ip[I_FREEZE], ip[I_ADAPT] = cfg.bounds, controller.freeze_on_saturation, cfg.adapt
            ip[I_IM11], ip[I_IW] = (-1, -1) if cfg.law == "full" else (2, 7)
            fp[F_C1], fp[F_C2], fp[F_C3], fp[F_C4], fp[F_LEAK] = cfg.c1, cfg.c2, cfg.c3, cfg.c4, cfg.leakage
            ip_params = inner.params
            fp[F_RADIUS], fp[F_M11_0], fp[F_K] = ip_params.R, ip_params.m11_upright, ip_params.K
            fp[F_A], fp[F_ML] = ip_params.m22 * ip_params.m33, ip_params.m23
            self.gains, self.x0, self.floor = inner.gains.copy(), inner.x0.copy(), inner.floor.copy()
            self.true_state = inner.true_state.copy()
            self.inertia = np.array(inner.inertia_indices(), np.int64)
            if isinstance(controller, SpeedLoop):
                ip[I_SPEED] = 1
                c = controller.config
                fp[F_KV], fp[F_WF], fp[F_AMAX] = c.k_v, c.w_f, c.alpha_max
        # Events (their steps from the timeline, as the Python loop has them) and faults.
        ip[I_KPAY], ip[I_KPUSH_ON], ip[I_KPUSH_OFF] = events.payload, events.push_on, events.push_off
        ip[I_KPUSH_PERIOD], ip[I_KKICK_ON], ip[I_KKICK_OFF] = events.push_period, events.kick_on, events.kick_off
        if scenario.payload:
            fp[F_PAY] = scenario.payload["mass_factor"]
        if scenario.push:
            fp[F_PUSH_F] = scenario.push["force_n"]
        f = fault_set
        if f.kick:
            fp[F_KICK_F], ip[I_KICK_LAT] = f.kick["force_n"], f.kick["lateral"]
        if f.sensor:
            ip[I_SENS_MODE] = 2 if f.sensor["mode"] == "zero" else 1
            fp[F_SENS_T], fp[F_SENS_DUR] = f.sensor["t_s"], f.sensor["duration_s"]
        if f.bias:
            ip[I_BIAS] = 1
            fp[F_BIAS_T], fp[F_BIAS_G] = f.bias["t_s"], f.bias["gyro_rad_s"]
            fp[F_BIAS_P] = math.radians(f.bias["pitch_deg"])
        if f.slip:
            ip[I_SLIP], ip[I_SLIP_WHEEL] = 1, f.slip["wheel"] == "right"
            fp[F_SLIP_T], fp[F_SLIP_DUR] = f.slip["t_s"], f.slip["duration_s"]
        self.slip = np.zeros(3)
        if f.motor:
            ip[I_MOTOR], ip[I_MOTOR_LEFT] = 1, f.motor["wheel"] == "left"
            fp[F_MOTOR_T], fp[F_MOTOR_F] = f.motor["t_s"], f.motor["torque_factor"]
        ip[I_DELAY] = f.delay
        if f.rate:
            ip[I_RATE], fp[F_RATE_T], fp[F_RATE_HZ] = 1, f.rate["t_s"], f.rate["control_rate_hz"]
        self.queue = np.zeros((f.delay + 1, 2))
        # Sensor noise: the same stream of normal draws as SensorModel.corrupt, drawn block by block.
        self.sensor_model = sensor_model
        ip[I_IDEAL] = sensor_model.ideal
        ip[I_COUNTS] = sensor_model.noise.encoder_counts_per_rev
        fp[F_GB], fp[F_GN], fp[F_PB], fp[F_PN], _, fp[F_EN] = sensor_model.parameters()
        # The plant.
        self.y, self.held = np.zeros(SENSOR_SIZE), np.zeros(SENSOR_SIZE)
        # Placeholders for the MuJoCo arrays an analytic plant has not, each as wide as a row of
        # the real one (xfrc_applied, body_inertia, cfrc_ext): no index the loop uses falls outside.
        empty2, empty1 = np.zeros((1, 6)), np.zeros(1)
        if isinstance(plant, plants.MujocoPlant):
            m, d = plant.model, plant.data
            ip[I_PLANT], ip[I_BODY] = PLANT_MUJOCO, plant.body_id
            ip[I_ROOT_Q], ip[I_ROOT_V] = plant.idx.root_qpos, plant.idx.root_dof
            ip[I_WHEEL_Q : I_WHEEL_Q + 2] = plant.idx.wheel_qpos
            ip[I_WHEEL_V : I_WHEEL_V + 2] = plant.idx.wheel_dof
            ip[I_WHEEL_B : I_WHEEL_B + 2] = plant.wheel_body_ids
            ip[I_ACT : I_ACT + 2] = plant.actuator_ids
            st[S_YAW_PREV], st[S_TURNS], st[S_S], st[S_V], st[S_STEPS] = plant.loop_state()
            self.mj = (m._address, d._address, d.qpos, d.qvel, d.ctrl, d.sensordata)
            self.mj += (np.array(plant.sensor_columns, np.int64), d.xfrc_applied, m.body_mass, m.body_inertia)
            self.mj += (d.cfrc_ext, _time_view(d))
            self.analytic = (np.zeros(6), np.zeros(2), analytic.coefficients(p), analytic.coefficients(p))
        else:
            ip[I_PLANT] = PLANT_FULL if plant.variant == "full" else PLANT_PAPER
            self.mj = (0, 0, empty1, empty1, empty1, empty1, np.zeros(1, np.int64), empty2, empty1, empty2)
            self.mj += (empty2, empty1)
            after = plant.params
            if scenario.payload:
                import dataclasses

                k = scenario.payload["mass_factor"]
                after = dataclasses.replace(p, M=p.M * k, Ixx=p.Ixx * k, Iyy=p.Iyy * k, Izz=p.Izz * k)
            self.analytic = (plant.state, plant.xy, plant.coefficients, analytic.coefficients(after))
        self.ip, self.fp, self.st = ip, fp, st

    def advance(self, k0: int, k1: int, buf: np.ndarray, extra: np.ndarray) -> tuple[int, int]:
        """Run steps k0 .. k1-1; (status code, stop step)."""
        if self.ip[I_IDEAL]:
            normals = np.zeros((1, 6))
        else:
            normals = self.sensor_model.rng.standard_normal((k1 - k0, 6))
        return _block(
            k0, k1, self.ip, self.fp, self.st, self.x, self.gains, self.x0, self.floor, self.inertia,
            self.true_state, self.lqr_k, self.lqr_p, self.y, self.held, self.slip, normals, self.queue, buf, extra,
            *self.mj, *self.analytic, *self.law,
        )  # fmt: skip


@numba.njit(cache=True, nogil=True)
def replay(madr, dadr, ctrl, act_l, act_r, tau):
    """Open-loop replay of wheel torques (n, 2) from the current state: the physics work alone (benchmark)."""
    for k in range(tau.shape[0]):
        ctrl[act_l] = tau[k, 0]
        ctrl[act_r] = tau[k, 1]
        mj_step2(madr, dadr)
        mj_step1(madr, dadr)
