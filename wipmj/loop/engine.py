"""The episode loop, written once, run two ways: compiled by numba, or as Python from the same source.

`run_block` steps an episode through stages in data-flow order — events, truth, sensors, their
timing and faults, estimate, reference, control, mixer and adaptation, actuator, record, plant
step — each a small function that numba compiles (`register_jitable`) and that runs as plain
Python too. `Loop` is the engine's boundary: it takes documented inputs (plant, controller,
scenario, timeline, law), checks them once, fills the settings record (wipmj/loop/records.py) and
calls `run_block` compiled, or its Python source (`compiled=False`: the readable reference, to step
through in a debugger). Both give bit-identical episodes (tests/test_engine.py).

The maths is not written here: the laws (controllers/laws.py), estimator, sensor noise, faults,
mixer and analytic RK4 (wipmj/*.py) are the functions both ways call. A controller is a value: a
built-in's law, a LawController's compiled law (`law_fn`), or a Python controller whose output the
loop asks for at each control tick (it returns to `Loop`, which calls the controller and resumes).
MuJoCo's mj_step2/mj_step1 are called as external C symbols from compiled code and through ctypes
from Python (wipmj/robot/mjlib.py, ../shared/PERF-NOTES.md). Between blocks of BLOCK_S simulated
seconds control returns to Python: sinks get their block, progress is reported, Ctrl-C is honoured.
"""

from __future__ import annotations

import math
import os
import re
import sys

import mujoco
import numba
import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic, overload, register_jitable

from controllers import laws
from controllers.backstepping import AdaptiveBackstepping
from controllers.base import LawController
from controllers.lqr import Lqr
from controllers.reference import Reference
from controllers.speed_loop import SpeedLoop
from wipmj.loop import records, timeline
from wipmj.loop.external import ExternalTorques
from wipmj.loop.records import (
    CTRL_BACKSTEPPING,
    CTRL_EXTERNAL,
    CTRL_LAW,
    CTRL_LQR,
    CTRL_PYTHON,
    EXTRA_NORMALS,
    EXTRA_QPOS,
    EXTRA_QVEL,
    EXTRA_SENSORS,
    LAW_CODES,
    PLANT_FULL,
    PLANT_MUJOCO,
    PLANT_PAPER,
    ROW_ESTIMATE,
    ROW_LYAPUNOV,
    ROW_REFERENCE,
    ROW_SATURATED,
    ROW_STATE,
    ROW_TAU,
    ROW_TRUTH,
    ROW_WHEELS,
)  # fmt: skip
from wipmj.robot import analytic, estimator, faults, mixer, motor, rolling, sensors
from wipmj.robot.mjlib import step_physics
from wipmj.robot.sensors import ENC_END, ENC_FIRST
from wipmj.robot.sensors import SIZE as SENSOR_SIZE


def borrowed(arrays):
    """The arrays of this tuple (or this array) as views that numba does not reference-count; as
    Python, the arrays themselves. run_block takes its arrays through this once: each array a
    compiled stage touches otherwise costs an atomic incref and decref wherever numba copies the
    reference (every stage's unpacking, every call), which was a third of the loop's time on the
    analytic plant. Safe because the views never outlive the call: run_block's caller holds the
    arrays, and no stage stores or returns one."""
    return arrays


@intrinsic
def _borrowed(typingctx, arrays):
    def strip(context, builder, ty, value):
        if isinstance(ty, types.Array):  # numba's array struct with a null meminfo and parent
            fields = context.data_model_manager[ty]
            for name in ("meminfo", "parent"):
                at = fields.get_field_position(name)
                value = builder.insert_value(value, cgutils.get_null_value(value.type.elements[at]), at)
            return value
        if isinstance(ty, types.BaseTuple):
            items = [strip(context, builder, t, builder.extract_value(value, i)) for i, t in enumerate(ty)]
            return context.make_tuple(builder, ty, items)
        return value

    def codegen(context, builder, signature, args):
        return strip(context, builder, signature.args[0], args[0])

    return arrays(arrays), codegen


@overload(borrowed)
def _borrowed_compiled(arrays):
    return lambda arrays: _borrowed(arrays)


# The built-in laws (controllers/ imports no numba): compiled where the loop calls them.
for _law in (laws.paper_law, laws.weighted_law, laws.full_law, laws.lyapunov, laws.lqr_law, laws.speed_filter):
    register_jitable(_law)

# What run_block returns: the episode goes on (or is over), ended, or waits for a Python controller.
RUNNING, DIVERGED, FELL, CONTROL, PROJECT = 0, 1, 2, 3, 4
TORQUE_DIVERGED = 5  # DIVERGED because the controller's torque was not finite (the state still was)
_BAD_WARNINGS = [int(w) for w in (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                                  mujoco.mjtWarning.mjWARN_BADQACC)]  # fmt: skip
W_BADQPOS, W_BADQVEL, W_BADQACC = _BAD_WARNINGS


# ---- the stages of one step, in data-flow order --------------------------------------------------


@register_jitable(inline="always")
def apply_events(k, c, s, mj):
    """Payload, push and kick on their steps (wipmj/loop/timeline.py): a payload scales the body's mass
    and inertia; a push or kick holds a force at the CoM, along the heading or to its left."""
    madr, dadr, qpos, qvel, ctrl, sd, cols, xfrc, body_mass, body_inertia, cfrc, warnings = mj
    mujoco_plant = c["plant"] == PLANT_MUJOCO
    if k == c["payload_at"] and mujoco_plant:
        b = c["body"]
        body_mass[b] *= c["payload_factor"]
        for j in range(3):
            body_inertia[b, j] *= c["payload_factor"]
    for kick in (False, True):
        if kick:
            edge = timeline.pulse(k, c["kick_on"], c["kick_off"], 0)
        else:
            edge = timeline.pulse(k, c["push_on"], c["push_off"], c["push_period"])
        if edge == 0:
            continue
        force = (c["kick_n"] if kick else c["push_n"]) if edge > 0 else 0.0
        lateral = kick and c["kick_lateral"] == 1
        if mujoco_plant:
            heading = (s["yaw_prev"] + s["turns"]) + (math.pi / 2 if lateral else 0.0)
            f = s["kick_f"] if kick else s["push_f"]
            f[0], f[1] = force * math.cos(heading), force * math.sin(heading)
            xfrc[c["body"], 0] = s["push_f"][0] + s["kick_f"][0]
            xfrc[c["body"], 1] = s["push_f"][1] + s["kick_f"][1]
            xfrc[c["body"], 2] = 0.0
        elif lateral:
            s["lateral"] = force
        else:
            s["force"] = force


@register_jitable(inline="always")
def take_truth(c, s, mj, an):
    """The ground truth zeta, zeta_dot into s["truth"]; DIVERGED (not finite, or MuJoCo reset its
    state after a bad qpos/qvel/qacc warning), FELL (beyond the fall limit) or RUNNING."""
    madr, dadr, qpos, qvel, ctrl, sd, cols, xfrc, body_mass, body_inertia, cfrc, warnings = mj
    ax, axy, prm, prm_after = an
    truth = s["truth"]
    unstable = False
    if c["plant"] == PLANT_MUJOCO:
        rv = c["root_v"]
        alpha = rolling.yaw_pitch(qpos[c["root_q"] + 3 : c["root_q"] + 7])[1]
        truth[0], truth[1], truth[2] = s["yaw_prev"] + s["turns"], s["s"], alpha
        truth[3] = -math.sin(alpha) * qvel[rv + 3] + math.cos(alpha) * qvel[rv + 5]
        truth[4], truth[5] = s["v"], qvel[rv + 4]
        bad = warnings[W_BADQPOS] + warnings[W_BADQVEL] + warnings[W_BADQACC]
        unstable = bad != c["bad_warnings"]
    else:
        for j in range(6):
            truth[j] = ax[j]
    total = 0.0
    for j in range(6):
        total += truth[j]
    if not math.isfinite(total) or unstable:
        return DIVERGED
    if abs(truth[2]) > c["fall_rad"]:
        return FELL
    return RUNNING


@register_jitable(inline="always")
def read_sensors(c, mj, an, y):
    """The exact sensor vector y (wipmj/robot/sensors.py layout): MuJoCo's sensordata, or the ideal rolling
    robot's readings in the analytic state."""
    madr, dadr, qpos, qvel, ctrl, sd, cols, xfrc, body_mass, body_inertia, cfrc, warnings = mj
    if c["plant"] == PLANT_MUJOCO:
        for j in range(SENSOR_SIZE):
            y[j] = sd[cols[j]]
    else:
        analytic.rolling_sensors(c["R"], c["D"], an[0], y)


@register_jitable(inline="always")
def add_noise(c, y, normals):
    """Sensor noise from six standard normal draws (sensors.corrupt), unless the sensors are ideal."""
    if c["ideal"] == 0:
        sensors.corrupt(
            y, normals, c["gyro_bias"], c["gyro_noise"], c["pitch_bias_deg"], c["pitch_noise_deg"], c["counts"],
            c["enc_noise"],
        )  # fmt: skip


@register_jitable(inline="always")
def sensor_timing(k, c, y, history, sample):
    """Each sensor's latency and sampling, in place: the IMU's and the encoders' readings of imu_delay
    and enc_delay steps ago (the first reading until there is one), taken every imu_every and
    enc_every steps and held between. history holds the last readings, row k mod its length."""
    depth = history.shape[0]
    if depth > 1:
        for j in range(SENSOR_SIZE):
            history[k % depth, j] = y[j]
        for j in range(SENSOR_SIZE):
            late = c["enc_delay"] if ENC_FIRST <= j < ENC_END else c["imu_delay"]
            y[j] = history[max(k - late, 0) % depth, j]
    if c["imu_every"] > 1 or c["enc_every"] > 1:
        for j in range(SENSOR_SIZE):
            every = c["enc_every"] if ENC_FIRST <= j < ENC_END else c["imu_every"]
            if k % every == 0:
                sample[j] = y[j]
            else:
                y[j] = sample[j]


@register_jitable(inline="always")
def sensor_faults(k, c, s, sig):
    """The sensor faults on y, in place, in their windows: IMU bias step, encoder slip, the gyro's
    saturation, then dropout (readings 0, identity orientation) or freeze (the reading at the window's
    start)."""
    y, held, slip, queue, history, sample = sig
    if timeline.since(k, c["bias_on"]):
        faults.imu_bias(y, c["bias_gyro"], c["bias_pitch_rad"])
    if c["slip_on"] >= 0:
        faults.encoder_slip(y, c["slip_wheel"], timeline.within(k, c["slip_on"], c["slip_off"]), slip)
    if timeline.since(k, c["gyro_limit_on"]):
        faults.gyro_saturation(y, c["gyro_limit"])
    if timeline.within(k, c["sensor_on"], c["sensor_off"]):
        if c["sensor_zero"] == 1:
            faults.dropout(y)
        else:
            if s["held"] == 0.0:
                held[:] = y
                s["held"] = 1.0
            y[:] = held


@register_jitable(inline="always")
def estimate(c, s, y):
    """zeta_hat, zeta_dot_hat into s["estimate"] (wipmj/robot/estimator.py; offsets and the heading's turn
    from the first reading)."""
    if s["est_init"] == 0.0:
        wrapped, a0 = rolling.yaw_pitch(y[3:7])
        s["off_phi"], s["off_alpha"] = 0.5 * (y[7] + y[8]), a0
        s["est_yaw"] = wrapped
        s["est_turns"] = estimator.nearest_turn(wrapped, c["theta0"]) - wrapped
        s["est_init"] = 1.0
    wrapped, s_hat, a_hat, om_hat, v_hat, ad_hat = estimator.estimate(c["R"], y, s["off_phi"], s["off_alpha"])
    s["est_turns"] = rolling.unwrap(s["est_yaw"], s["est_turns"], wrapped)
    s["est_yaw"] = wrapped
    e = s["estimate"]
    e[0], e[1], e[2], e[3], e[4], e[5] = wrapped + s["est_turns"], s_hat, a_hat, om_hat, v_hat, ad_hat


@register_jitable(inline="always")
def reference(k, c, s):
    """theta_d, alpha_d and their derivatives at t = k dt (controllers.reference.RampHeading)."""
    th, al = s["th_ref"], s["al_ref"]
    th[0], th[1], th[2], th[3] = c["theta0"] + c["theta_rate"] * (k * c["dt"]), c["theta_rate"], 0.0, 0.0
    al[0], al[1], al[2], al[3] = c["alpha_d"], 0.0, 0.0, 0.0


@register_jitable(inline="always")
def control_period(k, c):
    """Physics steps per control update at step k (longer after a rate drop)."""
    return c["rate_every"] if timeline.since(k, c["rate_on"]) else c["control_every"]


@register_jitable
def call_law(k, c, s, ctl, law_fn):
    """A LawController's law (law_fn, compiled): LawController.output's arguments, then the law, its
    output into s["tau1"], s["tau2"], s["lyap"] and its dx/dt into ctl's x_dot."""
    x, x_dot, gains, x0, floor, inertia, true_state, lqr_k, lqr_p, law_p, law_state, law_ref, inner_al = ctl
    th_ref, al_ref = s["th_ref"], s["al_ref"]
    for j in range(6):
        law_state[j] = s["estimate"][j]
    for j in range(4):
        law_ref[j], law_ref[4 + j] = th_ref[j], al_ref[j]
    law_ref[8] = c["v_d"]
    x_dot[:] = 0.0
    s["tau1"], s["tau2"], s["lyap"] = law_fn(law_p, x, x_dot, k * c["dt"], law_state, law_ref)


@register_jitable(inline="always")
def control(k, c, s, ctl):
    """A built-in law's output into s["tau1"], s["tau2"], s["lyap"] and its dx/dt into ctl's x_dot (or
    the torques set from outside)."""
    x, x_dot, gains, x0, floor, inertia, true_state, lqr_k, lqr_p, law_p, law_state, law_ref, inner_al = ctl
    est = s["estimate"]
    th_hat, a_hat, om_hat, v_hat, ad_hat = est[0], est[2], est[3], est[4], est[5]
    th_ref, al_ref = s["th_ref"], s["al_ref"]
    kind = c["ctrl"]
    if kind == CTRL_EXTERNAL:  # wheel torques set from outside (wipmj/loop/external.py)
        tau1, tau2 = mixer.to_generalized(c["R"], c["D"], s["ext_l"], s["ext_r"])
        lyap = 0.0
    elif kind == CTRL_LQR:
        tau1, tau2, lyap = laws.lqr_law(
            lqr_k, lqr_p, c["lqr_m11"], c["kp"], c["kd"], th_hat, om_hat, v_hat, a_hat, ad_hat, th_ref, al_ref,
            c["v_d"],
        )  # fmt: skip
    else:  # CTRL_BACKSTEPPING (controllers/backstepping.py), under the speed loop if asked
        n_in = c["n_adaptive"]
        if c["speed_loop"] == 1:
            fa, fad, fadd = laws.speed_filter(
                c["k_v"], c["w_f"], c["alpha_max"], c["v_d"], v_hat, x[n_in], x[n_in + 1], x[n_in + 2]
            )  # fmt: skip
            inner_al[0], inner_al[1], inner_al[2], inner_al[3] = x[n_in], x[n_in + 1], x[n_in + 2], fadd
            x_dot[n_in], x_dot[n_in + 1], x_dot[n_in + 2] = fa, fad, fadd
        else:
            inner_al[:] = al_ref
        sa, ca = math.sin(a_hat), math.cos(a_hat)
        c1, c2, c3, c4 = c["c1"], c["c2"], c["c3"], c["c4"]
        law = c["law"]
        if law == 2:
            tau1, tau2, xd13, z = laws.full_law(
                c1, c2, c3, c4, gains, th_hat, om_hat, v_hat, a_hat, ad_hat, sa, ca, th_ref, inner_al, x, c["radius"]
            )  # fmt: skip
            for j in range(13):
                x_dot[j] = xd13[j]
        else:  # the paper's law (0) or ours with its weight (1): the same arguments and state
            if law == 0:
                tau1, tau2, xd8, z = laws.paper_law(c1, c2, c3, c4, gains, th_hat, om_hat, v_hat, a_hat, ad_hat, sa,
                                                    ca, th_ref, inner_al, x)  # fmt: skip
            else:
                tau1, tau2, xd8, z = laws.weighted_law(c1, c2, c3, c4, gains, th_hat, om_hat, v_hat, a_hat, ad_hat,
                                                       sa, ca, th_ref, inner_al, x)  # fmt: skip
            for j in range(8):
                x_dot[j] = xd8[j]
        if c["leakage"] != 0.0 and c["adapt"] == 1:  # sigma-modification (backstepping.py)
            for j in range(n_in):
                x_dot[j] -= c["leakage"] * (x[j] - x0[j])
        m11 = c["m11_0"] + c["K"] * (math.sin(a_hat) * math.sin(a_hat))
        if law == 2:
            w = true_state[4] / ca - true_state[5] * ca
        else:
            w = c["m22m33"] / (c["m23"] * ca) - c["m23"] * ca
        vh, vt = laws.lyapunov(
            law == 0, z[0], z[1], z[2], z[3], x[:n_in], true_state, gains, c["n_heading"], m11, w, c["i_m11"],
            c["i_w"],
        )  # fmt: skip
        lyap = 0.0 + vh + vt
    s["tau1"], s["tau2"], s["lyap"] = tau1, tau2, lyap


@register_jitable(inline="always")
def mix_and_adapt(c, s, ctl, step_dt):
    """Wheel torques from tau1, tau2 (mixer, saturation at the motor limit), then the controller's state
    integrated over the control period (frozen under saturation if asked) and the built-ins' bounds."""
    x, x_dot, gains, x0, floor, inertia, true_state, lqr_k, lqr_p, law_p, law_state, law_ref, inner_al = ctl
    wl, wr = mixer.to_wheels(c["R"], c["D"], s["tau1"], s["tau2"])
    if c["ctrl"] == CTRL_EXTERNAL:  # exactly the torques given, not their round trip through tau1, tau2
        wl, wr = s["ext_l"], s["ext_r"]
    wl, wr, sl, sr = mixer.saturate(c["tau_max"], wl, wr)
    n_in = c["n_adaptive"]
    if c["k_state"]:
        if c["freeze"] == 1 and (sl or sr):
            for j in range(n_in):
                x_dot[j] = 0.0
        for j in range(c["k_state"]):
            x[j] = x[j] + step_dt * x_dot[j]
        if c["law"] == 2 and c["ctrl"] == CTRL_BACKSTEPPING:
            x[n_in - 1] = max(x[n_in - 1], 0.0)
        if c["bounds"] == 1:
            for j in inertia:
                x[j] = max(x[j], floor[j])
    s["wl"], s["wr"], s["sat_l"], s["sat_r"] = wl, wr, sl, sr


@register_jitable(inline="always")
def delay(c, s, queue):
    """The actuator delay: the command of `delay` control updates ago, zero before there is one."""
    periods = c["delay"]
    if periods == 0:
        return
    slot = int(s["q_head"])
    queue[slot, 0], queue[slot, 1] = s["wl"], s["wr"]
    s["q_head"] = (slot + 1) % (periods + 1)
    s["q_count"] = min(s["q_count"] + 1, periods + 1)
    if s["q_count"] > periods:
        oldest = int(s["q_head"]) % (periods + 1)
        s["wl"], s["wr"] = queue[oldest, 0], queue[oldest, 1]
    else:
        s["wl"], s["wr"] = 0.0, 0.0


@register_jitable(inline="always")
def actuate(k, c, s, period):
    """The torques the wheels get: the held command plus the excitation, through a weak or dead motor
    from its step on."""
    wl, wr = s["wl"], s["wr"]
    tick = k - k % period  # the last control update's step: the excitation is held with its command
    if timeline.since(tick, c["excite_on"]):
        n = tick - c["excite_on"]
        limit = c["tau_max"]  # the excitation's unit, and no more than the limit the mixer keeps to
        common = limit * c["excite_common"] * timeline.square(n, c["excite_period"])
        differential = (
            limit * c["excite_differential"] * timeline.square(n, int(round(c["excite_period"] * math.sqrt(2.0))))
        )
        wl = min(max(wl + common - differential, -limit), limit)
        wr = min(max(wr + common + differential, -limit), limit)
    if timeline.since(k, c["motor_on"]):
        return faults.motor_output(c["motor_left"] == 1, c["motor_factor"], wl, wr)
    return wl, wr


@register_jitable(inline="always")
def drive(c, mj, an, command_l, command_r):
    """The torques the wheels get from their motors for the commanded ones (wipmj/robot/motor.py), at
    each wheel's rate relative to the body: MuJoCo's hinge rates, or the analytic state's."""
    if c["motor_k"] == 0.0:  # ideal torque sources
        return command_l, command_r
    madr, dadr, qpos, qvel, ctrl, sd, cols, xfrc, body_mass, body_inertia, cfrc, warnings = mj
    if c["plant"] == PLANT_MUJOCO:
        rate_l, rate_r = qvel[c["wheel_v"][0]], qvel[c["wheel_v"][1]]
    else:
        x = an[0]
        rate_l, rate_r = rolling.relative_wheel_rates(c["R"], c["D"], x[3], x[4], x[5])
    g, k, r, v_max, tau_sat = c["gear"], c["motor_k"], c["motor_r"], c["motor_v_max"], c["motor_tau_sat"]
    return (
        motor.delivered(command_l, rate_l, g, k, r, v_max, tau_sat),
        motor.delivered(command_r, rate_r, g, k, r, v_max, tau_sat),
    )


@register_jitable(inline="always")
def record(k, c, s, ctl, row, extra, i, y, mj, an, command_l, command_r, applied_l, applied_r):
    """The step's row (episode.LAYOUT), and every record_every steps the extras (episode.EXTRAS) into
    row i of extra. A wheel is saturated at the mixer's limit, or where its motor's curve gave less
    than the command (drive)."""
    x = ctl[0]
    for j in range(6):
        row[ROW_TRUTH + j] = s["truth"][j]
        row[ROW_ESTIMATE + j] = s["estimate"][j]
    for j in range(3):
        row[ROW_REFERENCE + j], row[ROW_REFERENCE + 3 + j] = s["th_ref"][j], s["al_ref"][j]
    row[ROW_TAU], row[ROW_TAU + 1], row[ROW_WHEELS], row[ROW_WHEELS + 1] = s["tau1"], s["tau2"], applied_l, applied_r
    row[ROW_SATURATED] = 1.0 if applied_l != command_l else s["sat_l"]
    row[ROW_SATURATED + 1] = 1.0 if applied_r != command_r else s["sat_r"]
    row[ROW_LYAPUNOV] = s["lyap"]
    for j in range(c["k_state"]):
        row[ROW_STATE + j] = x[j]
    every = c["record_every"]
    if not (every and k % every == 0):
        return
    madr, dadr, qpos, qvel, ctrl, sd, cols, xfrc, body_mass, body_inertia, cfrc, warnings = mj
    e = extra[i]
    for j in range(SENSOR_SIZE):
        e[EXTRA_SENSORS + j] = y[j]
    q, qd = EXTRA_QPOS, EXTRA_QVEL
    if c["plant"] == PLANT_MUJOCO:
        rq, rv = c["root_q"], c["root_v"]
        e[EXTRA_NORMALS], e[EXTRA_NORMALS + 1] = cfrc[c["wheel_b"][0], 5], cfrc[c["wheel_b"][1], 5]
        for j in range(7):
            e[q + j] = qpos[rq + j]
        e[q + 7], e[q + 8] = qpos[c["wheel_q"][0]], qpos[c["wheel_q"][1]]
        for j in range(6):
            e[qd + j] = qvel[rv + j]
        e[qd + 6], e[qd + 7] = qvel[c["wheel_v"][0]], qvel[c["wheel_v"][1]]
    else:  # the MuJoCo coordinates of the ideal rolling state (axle at height R, wheels as the encoders)
        ax, axy = an[0], an[1]
        ideal = np.zeros(SENSOR_SIZE)
        analytic.rolling_sensors(c["R"], c["D"], ax, ideal)
        e[EXTRA_NORMALS], e[EXTRA_NORMALS + 1] = np.nan, np.nan
        e[q], e[q + 1], e[q + 2] = axy[0], axy[1], c["R"]
        for j in range(4):
            e[q + 3 + j] = ideal[3 + j]
        e[q + 7], e[q + 8] = ideal[7], ideal[8]
        e[qd], e[qd + 1], e[qd + 2] = ax[4] * math.cos(ax[0]), ax[4] * math.sin(ax[0]), 0.0
        for j in range(3):
            e[qd + 3 + j] = ideal[j]
        e[qd + 6], e[qd + 7] = ideal[9], ideal[10]


@register_jitable(inline="always")
def step_plant(k, c, s, mj, an, command_l, command_r, applied_l, applied_r):
    """One physics step: MuJoCo's with the commanded wheel torques (its actuators, torque sources or DC
    motors, deliver them; then its heading unwrapped and the distance s integrated, trapezoid on the
    axle's forward speed), or the analytic model's RK4 with the delivered ones (drive)."""
    madr, dadr, qpos, qvel, ctrl, sd, cols, xfrc, body_mass, body_inertia, cfrc, warnings = mj
    dt = c["dt"]
    if c["plant"] == PLANT_MUJOCO:
        v0 = s["v"]
        ctrl[c["act"][0]] = command_l / c["gear"]  # the actuator's control: motor-shaft torque
        ctrl[c["act"][1]] = command_r / c["gear"]
        step_physics(madr, dadr)
        rq, rv = c["root_q"], c["root_v"]
        wrapped, alpha = rolling.yaw_pitch(qpos[rq + 3 : rq + 7])
        v = math.cos(wrapped) * qvel[rv] + math.sin(wrapped) * qvel[rv + 1]
        s["s"] += 0.5 * (v0 + v) * dt
        s["v"] = v
        s["turns"] = rolling.unwrap(s["yaw_prev"], s["turns"], wrapped)
        s["yaw_prev"] = wrapped
    else:
        ax, axy, prm, prm_after = an
        old = ax.copy()
        coefficients = prm_after if 0 <= c["payload_at"] <= k else prm  # the payload event, from its step on
        full = c["plant"] == PLANT_FULL
        new = analytic.rk4_step(full, coefficients, old, applied_l, applied_r, s["force"], s["lateral"], dt)
        ax[:] = new
        for state in (old, new):
            axy[0] += 0.5 * dt * state[4] * math.cos(state[0])
            axy[1] += 0.5 * dt * state[4] * math.sin(state[0])


def run_block(k0, k1, r0, cfg, state, ctl, sig, mj, an, normals, buf, extra, law_fn):
    """Steps k0 .. k1-1 (row 0 of buf, extra and normals is step r0); (code, step): RUNNING at k1, or
    DIVERGED / FELL at that step, or CONTROL / PROJECT: a Python controller's tick at that step, which
    Loop answers before it runs on from there (state["phase"] says where the step resumes)."""
    cfg, state, ctl, sig, mj, an, normals, buf, extra = borrowed((cfg, state, ctl, sig, mj, an, normals, buf, extra))
    c, s = cfg[0], state[0]
    y, held, slip, queue, history, sample = sig
    for k in range(k0, k1):
        phase = s["phase"] if k == k0 else 0
        s["phase"] = 0
        python = c["ctrl"] == CTRL_PYTHON
        if phase == 0:
            apply_events(k, c, s, mj)
            code = take_truth(c, s, mj, an)
            if code != RUNNING:
                return code, k
            read_sensors(c, mj, an, y)
            add_noise(c, y, normals[k - r0])
            sensor_timing(k, c, y, history, sample)
            sensor_faults(k, c, s, sig)
            estimate(c, s, y)
            reference(k, c, s)
        period = control_period(k, c)
        if k % period == 0:
            if phase == 0:
                if python:
                    s["phase"] = 1
                    return CONTROL, k
                if c["ctrl"] == CTRL_LAW and law_fn is not None:  # the law as a value: its function pointer
                    call_law(k, c, s, ctl, law_fn)
                else:
                    control(k, c, s, ctl)
            if phase <= 1:
                if not math.isfinite(s["tau1"] + s["tau2"]):  # a diverging controller
                    return TORQUE_DIVERGED, k
                mix_and_adapt(c, s, ctl, period * c["dt"])
                if python and c["k_state"] > 0:
                    s["phase"] = 2
                    return PROJECT, k
            delay(c, s, queue)
        command_l, command_r = actuate(k, c, s, period)
        applied_l, applied_r = drive(c, mj, an, command_l, command_r)
        record(k, c, s, ctl, buf[k - r0], extra, k - r0, y, mj, an, command_l, command_r, applied_l, applied_r)
        step_plant(k, c, s, mj, an, command_l, command_r, applied_l, applied_r)
    return RUNNING, k1


_run_block_compiled = numba.njit(cache=True, nogil=True)(run_block)  # nogil: batch.run_batch runs threads


# ---- the law as a value --------------------------------------------------------------------------

# A LawController's law, compiled (controllers/base.py): the loop calls it through a function pointer
# of this one type, so the loop is compiled once for every such law (and once with law_fn None, the
# branch pruned, for the other controllers: typing a function pointer argument costs ~10 us per call).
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
    """The compiled form of a LawController's law; LawError naming the controller and numba's first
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


# What the loop does in a built-in controller's place: one that brings its own runs as Python.
_REPLACED_METHODS = ("output", "initial_state", "project")


def _exactly(controller, kinds: tuple) -> bool:
    """Exactly one of these built-in types (not a subclass), no replaced method set on the instance."""
    return type(controller) in kinds and not any(name in vars(controller) for name in _REPLACED_METHODS)


def has_compiled_law(controller) -> bool:
    """True for the built-in controllers whose law the loop implements (exactly: a subclass, a wrapper
    or a lookalike may change any of it, so it runs its own code, as Python), and for a LawController
    that keeps LawController's output and project (the loop runs its law); False for any other
    controller, which the loop calls as Python at each control tick."""
    if isinstance(controller, LawController):
        return callable(type(controller).law) and all(
            getattr(type(controller), name) is getattr(LawController, name) and name not in vars(controller)
            for name in ("output", "project")
        )
    if type(controller) is SpeedLoop:
        return _exactly(controller, (SpeedLoop,)) and _exactly(controller.inner, (AdaptiveBackstepping,))
    return _exactly(controller, (AdaptiveBackstepping, Lqr, ExternalTorques))


class EngineError(ValueError):
    """An input the engine cannot run."""


class LawError(EngineError):
    """A LawController's law that numba cannot compile; `reason` is numba's first line."""

    def __init__(self, name: str, reason: str):
        reason = re.sub(r"\x1b\[[0-9;]*m", "", reason)  # numba colours its messages where colorama is installed
        super().__init__(f"controller {name!r}: its law does not compile ({reason})")
        self.reason = reason


class ControllerError(Exception):
    """A Python controller raised, or returned the wrong shapes or a non-finite torque, at a control
    tick (`step`); its cause is the controller's own exception, traceback and all."""

    def __init__(self, message: str, step: int):
        super().__init__(message)
        self.step = step


def where(exc: BaseException) -> str:
    """ " (FILE:LINE)" of the innermost frame of an exception's traceback outside wipmj itself (the
    user's line), or "" if every frame is ours."""
    import traceback
    from pathlib import Path

    ours = Path(__file__).resolve().parents[1]
    frames = [f for f in traceback.extract_tb(exc.__traceback__) if ours not in Path(f.filename).resolve().parents]
    return f" ({frames[-1].filename}:{frames[-1].lineno})" if frames else ""


_ANNOUNCED = "WIPMJ_COMPILE_ANNOUNCED"  # set once said: worker processes inherit it and keep quiet


def announce_compilation() -> None:
    """Say once per process tree, on stderr, when the loop is compiled rather than loaded from the
    cache (wipmj/__init__.py keys the cache by the sources: an edit is a fresh, empty directory).
    Called before a study starts its workers (studies/workers.py) and by every compiled Loop."""
    if os.environ.get(_ANNOUNCED):
        return
    os.environ[_ANNOUNCED] = "1"
    import wipmj

    if not wipmj.numba_holds(_run_block_compiled, "engine*run_block*.nbi"):
        sys.stderr.write("wipmj: compiling the simulation engine (once after install or upgrade, ~15 s) ...\n")
        sys.stderr.flush()


# ---- the engine's boundary -----------------------------------------------------------------------


class Loop:
    """One episode's loop: its settings, state and arrays, run block by block compiled or as Python.

    Inputs: the plant (MujocoPlant: its MjModel/MjData are stepped in place; AnalyticPlant: its state),
    the controller, the scenario, its timeline (wipmj/loop/timeline.py), the sensor model, record_every
    (the extras every this many steps, 0 never) and compiled. The controller's law is a value: built-in,
    a LawController's compiled law (compile_law), or Python, asked at each control tick.
    """

    def __init__(self, plant, controller, scenario, tl, sensor_model, record_every: int, compiled: bool = True):
        from wipmj.robot import plants

        self.compiled = compiled
        if compiled:
            announce_compilation()
        self.controller = controller
        self.sensor_model = sensor_model
        self.dt = dt = plant.dt
        p = plant.params
        c = {"dt": dt, "R": p.R, "D": p.D, "tau_max": p.tau_max, "record_every": record_every}
        c["gear"], c["motor_k"], c["motor_r"], c["motor_v_max"], c["motor_tau_sat"] = p.motor
        c["fall_rad"] = math.radians(scenario.run["fall_limit_deg"])
        ref = scenario.reference
        c["theta0"], c["theta_rate"] = ref["theta0_rad"], ref["theta_rate_rad_s"]
        c["alpha_d"], c["v_d"] = math.radians(ref["alpha_deg"]), ref["v_d_m_s"]
        c.update(timeline.settings(tl))
        self.x = np.ascontiguousarray(controller.initial_state(), dtype=np.float64).copy()
        c["k_state"] = len(self.x)
        self.law_fn = None
        law_p = np.zeros(0)
        c.update(self._controller(controller))
        if c["ctrl"] == CTRL_LAW:
            law_p = np.ascontiguousarray(controller.law_parameters(), dtype=np.float64)
            self.law_fn = compile_law(controller) if compiled else type(controller).law
        inner = controller.inner if isinstance(controller, SpeedLoop) else controller
        gains = x0 = floor = true_state = np.zeros(1)
        inertia = np.zeros(0, np.int64)
        lqr_k, lqr_p = np.zeros(3), np.zeros((3, 3))
        if c["ctrl"] == CTRL_BACKSTEPPING:
            gains, x0, floor = inner.gains.copy(), inner.x0.copy(), inner.floor.copy()
            true_state, inertia = inner.true_state.copy(), np.array(inner.inertia_indices(), np.int64)
        elif c["ctrl"] == CTRL_LQR:
            lqr_k, lqr_p = inner.K.copy(), inner.P.copy()
        self.x_dot = np.zeros(len(self.x))
        # ... and scratch: the law's state and reference arrays, the inner loop's tilt reference
        self.ctl = (self.x, self.x_dot, gains, x0, floor, inertia, true_state, lqr_k, lqr_p, law_p, np.zeros(6),
                    np.zeros(9), np.zeros(4))  # fmt: skip
        # Sensor noise: the same stream of normal draws as SensorModel.corrupt, drawn block by block.
        noise = sensor_model.noise
        c["ideal"], c["counts"] = int(sensor_model.ideal), noise.encoder_counts_per_rev
        c["gyro_bias"], c["gyro_noise"], c["pitch_bias_deg"], c["pitch_noise_deg"], _, c["enc_noise"] = (
            sensor_model.parameters()
        )
        history = np.zeros((max(tl.imu_delay, tl.enc_delay) + 1, SENSOR_SIZE))  # sensor_timing's readings
        self.sig = (np.zeros(SENSOR_SIZE), np.zeros(SENSOR_SIZE), np.zeros(3), np.zeros((tl.delay + 1, 2)), history,
                    np.zeros(SENSOR_SIZE))  # fmt: skip
        s = records.as_dict(records.new(records.STATE))
        if isinstance(plant, plants.MujocoPlant):
            m, d = plant.model, plant.data
            c["plant"], c["body"] = PLANT_MUJOCO, plant.body_id
            c["root_q"], c["root_v"] = plant.idx.root_qpos, plant.idx.root_dof
            c["wheel_q"], c["wheel_v"] = list(plant.idx.wheel_qpos), list(plant.idx.wheel_dof)
            c["wheel_b"], c["act"] = list(plant.wheel_body_ids), list(plant.actuator_ids)
            warnings = d.warning.number  # a view of MjData's warning counters
            c["bad_warnings"] = int(warnings[W_BADQPOS] + warnings[W_BADQVEL] + warnings[W_BADQACC])
            s["yaw_prev"], s["turns"], s["s"], s["v"] = plant.loop_state()
            self.mj = (m._address, d._address, d.qpos, d.qvel, d.ctrl, d.sensordata,
                       np.array(plant.sensor_columns, np.int64), d.xfrc_applied, m.body_mass, m.body_inertia,
                       d.cfrc_ext, warnings)  # fmt: skip
            self.an = (np.zeros(6), np.zeros(2), analytic.coefficients(p), analytic.coefficients(p))
        elif isinstance(plant, plants.AnalyticPlant):
            c["plant"] = PLANT_FULL if plant.variant == "full" else PLANT_PAPER
            # Placeholders for the MuJoCo arrays, each as wide as a row of the real one: no index falls outside.
            e1, e6 = np.zeros(1), np.zeros((1, 6))
            warnings = np.zeros((8, 2), np.int32)[:, 1]  # strided, as MjData's view
            self.mj = (0, 0, e1, e1, e1, e1, np.zeros(1, np.int64), e6, e1, e6, e6, warnings)
            after = plant.with_mass_scaled(tl.payload_factor)
            self.an = (plant.state, plant.xy, plant.coefficients, analytic.coefficients(after))
        else:
            raise EngineError(f"plant {type(plant).__name__!r}: expected a MujocoPlant or an AnalyticPlant")
        cfg = records.from_dict(c, records.SETTINGS)  # checks every name against the record type
        if compiled:
            self.cfg, self.state, self._run = cfg, records.from_dict(s, records.STATE), _run_block_compiled
        else:
            self.cfg, self.state, self._run = [records.as_dict(cfg)], [s], run_block

    @staticmethod
    def _controller(controller) -> dict:
        """The controller's settings: which law runs, and its gains and sizes."""
        n_adaptive, freeze = int(controller.n_adaptive), int(bool(controller.freeze_on_saturation))
        c = {"n_adaptive": n_adaptive, "freeze": freeze}
        if not has_compiled_law(controller):
            return {**c, "ctrl": CTRL_PYTHON}
        inner = controller.inner if isinstance(controller, SpeedLoop) else controller
        if isinstance(inner, LawController):
            return {**c, "ctrl": CTRL_LAW}
        if isinstance(inner, ExternalTorques):
            return {**c, "ctrl": CTRL_EXTERNAL}
        if isinstance(inner, Lqr):
            cfg = inner.config
            return {**c, "ctrl": CTRL_LQR, "lqr_m11": inner.m11, "kp": cfg.kp_heading, "kd": cfg.kd_heading}
        cfg, ip = inner.config, inner.params
        c.update(ctrl=CTRL_BACKSTEPPING, law=LAW_CODES[cfg.law], n_adaptive=inner.n_adaptive,
                 n_heading=inner.n_heading, bounds=int(cfg.bounds), adapt=int(cfg.adapt),
                 c1=cfg.c1, c2=cfg.c2, c3=cfg.c3, c4=cfg.c4, leakage=cfg.leakage,
                 radius=ip.R, m11_0=ip.m11_upright, K=ip.K, m22m33=ip.m22 * ip.m33, m23=ip.m23)  # fmt: skip
        c["i_m11"], c["i_w"] = (-1, -1) if cfg.law == "full" else (2, 7)
        if isinstance(controller, SpeedLoop):
            sc = controller.config
            c.update(speed_loop=1, k_v=sc.k_v, w_f=sc.w_f, alpha_max=sc.alpha_max)
        return c

    @property
    def s(self):
        """The loop's state record (readable and writable by name, s["tau1"]: records.STATE)."""
        return self.state[0]

    def advance(self, k0: int, k1: int, buf: np.ndarray, extra: np.ndarray) -> tuple[int, int]:
        """Run steps k0 .. k1-1 into buf, extra (row 0 is step k0); (code, stop step): RUNNING at k1,
        or DIVERGED / FELL there. ControllerError if a Python controller fails at a tick."""
        if self.cfg[0]["ideal"]:
            normals = np.zeros((k1 - k0, 6))
        else:
            normals = self.sensor_model.rng.standard_normal((k1 - k0, 6))
        k = k0
        while True:
            code, k = self._run(
                k, k1, k0, self.cfg, self.state, self.ctl, self.sig, self.mj, self.an, normals, buf, extra, self.law_fn
            )  # fmt: skip
            if code == CONTROL:
                self._control(k)
            elif code == PROJECT:
                self.x[:] = self.controller.project(self.x.copy())
            else:
                return code, k

    def _control(self, k: int) -> None:
        """A Python controller's output at step k, into the state the loop resumes from."""
        s, t = self.s, k * self.dt
        est, th, al = s["estimate"], s["th_ref"], s["al_ref"]
        ref = Reference(theta=tuple(th.tolist()), alpha=tuple(al.tolist()), v_d=float(self.cfg[0]["v_d"]))
        try:
            out = self.controller.output(t, tuple(est[:3].tolist()), tuple(est[3:].tolist()), ref, self.x.copy())
            tau1, tau2, lyap = float(out.tau[0]), float(out.tau[1]), float(out.lyapunov)
            if len(out.tau) != 2 or np.shape(out.x_dot) != np.shape(self.x):
                raise ValueError(f"output tau of {len(out.tau)} values, x_dot of shape {np.shape(out.x_dot)}")
        except Exception as exc:  # a user's controller failed: the episode ends here, with the reason
            message = f"{self.controller.name} at t = {t:.3f} s: {type(exc).__name__}: {exc}{where(exc)}"
            raise ControllerError(message, k) from exc
        s["tau1"], s["tau2"], s["lyap"] = tau1, tau2, lyap
        self.x_dot[:] = out.x_dot

    def set_external(self, tau_l: float, tau_r: float) -> None:
        """The wheel torques [N m] an ExternalTorques controller applies from the next control update."""
        self.s["ext_l"], self.s["ext_r"] = tau_l, tau_r

    def plant_bookkeeping(self) -> tuple[float, float, float]:
        """(previous yaw, turns, s) of a MuJoCo plant stepped here, for MujocoPlant.resume."""
        s = self.s
        return float(s["yaw_prev"]), float(s["turns"]), float(s["s"])


@numba.njit(cache=True, nogil=True)
def replay(madr, dadr, ctrl, act_l, act_r, tau):
    """Open-loop replay of wheel torques (n, 2) from the current state: the physics work alone (benchmark)."""
    for k in range(tau.shape[0]):
        ctrl[act_l] = tau[k, 0]
        ctrl[act_r] = tau[k, 1]
        step_physics(madr, dadr)
