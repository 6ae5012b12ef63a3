"""Many MuJoCo episodes stepped together (mujoco.batch), estimator and controller vectorised in numpy.

The same equations as estimator.py and mixer.py, one numpy operation for all N episodes, and
the backstepping laws of controllers/laws.py called on columns (one per episode); a test checks
that the results equal the same episodes run one at a time by runner.run_episode. Only per-episode summaries are kept
(no traces), so memory does not grow with the episode length.

Supported: the backstepping family with the paper regressors (the paper's law and ours:
backstepping, -weighted, -fixed, -safe, -normalised) and LQR; ideal sensors; per-episode initial tilt,
rider mass, CoM height, ground friction and gain scale; the payload event.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time

import mujoco
import mujoco.batch
import numpy as np

from controllers import AdaptiveBackstepping, Lqr
from wipmj import catalog, metrics, model, rolling, sensors
from wipmj.scenario import Scenario, reference_trajectory

VARIABLES = {
    "rider_mass_factor": "pendulum mass and inertia scale [-]",
    "com_height_factor": "pendulum CoM height scale [-] (inertia about the CoM unchanged)",
    "alpha0_deg": "initial tilt [deg]",
    "friction": "wheel-ground friction coefficient [-]",
    "gain_scale": "scale on the tilt gains c3, c4 [-] (c3 c4 scales by its square)",
    "initial_fraction": "initial estimates as a fraction of their true values [-]",
}


class BatchError(ValueError):
    """A scenario or controller the batched runner does not support."""


@dataclasses.dataclass(frozen=True)
class Variant:
    """One episode's deviations from the scenario and the MJCF."""

    rider_mass_factor: float = 1.0
    com_height_factor: float = 1.0
    alpha0_deg: float | None = None  # None: the scenario's
    friction: float | None = None  # None: the scenario's / the MJCF's
    gain_scale: float = 1.0
    initial_fraction: float | None = None  # None: the scenario's / the controller's


def variant_model(base: mujoco.MjModel, v: Variant, scenario_friction: float | None) -> mujoco.MjModel:
    """A copy of the model with this variant's physical parameters."""
    m = _copy(base)
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, model.BODY)
    m.body_mass[body] *= v.rider_mass_factor
    m.body_inertia[body] *= v.rider_mass_factor
    m.body_ipos[body, 2] *= v.com_height_factor
    mu = v.friction if v.friction is not None else scenario_friction
    if mu is not None:  # as MujocoPlant.set_friction
        m.geom_friction[model.ground_and_wheel_geoms(m), 0] = mu
    return m


def _copy(m: mujoco.MjModel) -> mujoco.MjModel:
    return copy.deepcopy(m)


def make_variant_controller(name: str, p, scenario: Scenario, v: Variant):
    """The controller an episode of this variant uses (tilt gains scaled by gain_scale)."""
    overrides = dict(scenario.controller)
    if name == "lqr" and (v.gain_scale != 1.0 or v.initial_fraction is not None):
        raise BatchError(
            "gain_scale and initial_fraction act on the backstepping tilt gains and estimates; LQR has neither"
        )
    if v.gain_scale != 1.0:
        base = catalog.backstepping_config(name, overrides)
        overrides["c3"] = base.c3 * v.gain_scale
        overrides["c4"] = base.c4 * v.gain_scale
    if v.initial_fraction is not None:
        overrides["initial_fraction"] = v.initial_fraction
    return catalog.make_controller(name, p, overrides)


def variant_scenario(scenario: Scenario, v: Variant) -> Scenario:
    """The scenario with this variant's initial tilt and ground friction."""
    zeta0 = scenario.zeta0.copy()
    if v.alpha0_deg is not None:
        zeta0[2] = math.radians(v.alpha0_deg)
    friction = v.friction if v.friction is not None else scenario.friction
    return dataclasses.replace(scenario, zeta0=zeta0, friction=friction)


class _VectorBackstepping:
    """AdaptiveBackstepping over N episodes: the same law function (controllers/laws.py) on columns."""

    def __init__(self, ctrls: list[AdaptiveBackstepping]):
        cfg = ctrls[0].config
        if cfg.law == "full":
            raise BatchError("the batched runner implements the paper and weighted laws (paper regressors) only")
        self.law = ctrls[0]._law
        self.c = {k: np.array([getattr(c.config, k) for c in ctrls]) for k in ("c1", "c2", "c3", "c4", "leakage")}
        self.adapt = np.array([c.config.adapt for c in ctrls])
        self.bounds = np.array([c.config.bounds for c in ctrls])
        self.freeze = np.array([c.freeze_on_saturation for c in ctrls])
        self.gains = np.stack([c.gains for c in ctrls]).T  # (k, N): gains[i] is one column
        self.x0 = np.stack([c.initial_state() for c in ctrls])
        self.floor = np.stack([c._floor for c in ctrls])
        self.inertia = ctrls[0].inertia_indices()

    def output(self, zeta, zeta_dot, ref, x):
        c = self.c
        alpha = zeta[:, 2]
        tau1, tau2, x_dot, _ = self.law(
            c["c1"],
            c["c2"],
            c["c3"],
            c["c4"],
            self.gains,
            zeta[:, 0],
            zeta_dot[:, 0],
            zeta_dot[:, 1],
            alpha,
            zeta_dot[:, 2],
            np.sin(alpha),
            np.cos(alpha),
            ref.theta,
            ref.alpha,
            x.T,
        )
        x_dot = np.stack(x_dot, axis=1)
        leak = self.adapt & (c["leakage"] != 0)
        x_dot[leak] -= c["leakage"][leak, None] * (x[leak] - self.x0[leak])
        return tau1, tau2, x_dot

    def project(self, x):
        if self.bounds.any():
            idx = self.inertia
            x[np.ix_(self.bounds, idx)] = np.maximum(x[np.ix_(self.bounds, idx)], self.floor[np.ix_(self.bounds, idx)])
        return x


class _VectorLqr:
    def __init__(self, ctrls: list[Lqr]):
        self.K = np.stack([c.K for c in ctrls])
        self.m11 = np.array([c.m11 for c in ctrls])
        self.kp = np.array([c.config.kp_heading for c in ctrls])
        self.kd = np.array([c.config.kd_heading for c in ctrls])
        self.freeze = np.zeros(len(ctrls), dtype=bool)

    def output(self, zeta, zeta_dot, ref, x):
        e = zeta[:, 0] - ref.theta[0]
        e_dot = zeta_dot[:, 0] - ref.theta[1]
        tau1 = self.m11 * (ref.theta[2] - self.kp * e - self.kd * e_dot)
        xl = np.stack([zeta[:, 2] - ref.alpha[0], zeta_dot[:, 2] - ref.alpha[1], zeta_dot[:, 1] - ref.v_d], axis=1)
        tau2 = -np.sum(self.K * xl, axis=1)
        return tau1, tau2, np.zeros_like(x)

    def project(self, x):
        return x


SUPPORTED = (
    "backstepping",
    "backstepping-weighted",
    "backstepping-safe",
    "backstepping-fixed",
    "backstepping-normalised",
    "lqr",
)


def check_supported(scenario: Scenario, controller: str) -> None:
    """Raise BatchError for what the batched runner does not implement."""
    if controller not in SUPPORTED:
        raise BatchError(
            f"controller {controller!r}: the batched runner implements {', '.join(SUPPORTED)} "
            "(the paper and weighted laws with the paper regressors, and LQR)"
        )
    if not scenario.sensors.ideal:
        raise BatchError("the batched runner supports ideal sensors only (scenario has [sensors] noise)")
    if scenario.push or scenario.faults:
        raise BatchError(
            "the batched runner does not support [push] or fault sections ("
            + ", ".join(scenario.faults)
            + "); use wipmj run or validate"
        )
    if scenario.run["control_rate_hz"]:
        raise BatchError("the batched runner runs the controller at the physics rate (no control_rate_hz)")


def run_batch(
    scenario: Scenario,
    controller: str,
    variants: list[Variant],
    model_path=None,
    nthread: int = 1,
    timings: dict | None = None,
) -> list[dict]:
    """Run len(variants) episodes together; returns one summary dict per episode (metrics.summarize keys).

    timings, if given, receives the seconds spent in the loop and in mujoco.batch stepping.
    """
    check_supported(scenario, controller)
    base = model.load_model(model_path)
    N = len(variants)
    models = [variant_model(base, v, scenario.friction) for v in variants]
    params = [model.extract_params(m) for m in models]
    ctrls = [make_variant_controller(controller, p, scenario, v) for p, v in zip(params, variants)]
    vec = _VectorBackstepping(ctrls) if isinstance(ctrls[0], AdaptiveBackstepping) else _VectorLqr(ctrls)
    names = ctrls[0].state_names

    b = mujoco.batch.Batch(base, N, nthread=nthread, persistent=True)
    b.set_models(models)
    qpos, qvel, ctrl, sd = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl"), b.bind("sensordata")
    sim_time = b.bind("time")  # MuJoCo resets a simulation that goes unstable: its time jumps back
    idx = rolling.Indices(base)
    # Initial states exactly as MujocoPlant makes them: settle upright for 0.5 s to find each
    # variant's static sink-in (here all at once), then start rolling at the scenario's state.
    scratch = mujoco.MjData(base)
    b.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
    upright = []
    for p in params:
        rolling.set_state(base, scratch, p, idx, np.zeros(3), np.zeros(3), p.R)
        upright.append(scratch.qpos.copy())
    qpos[:] = np.stack(upright)
    qvel[:] = 0.0
    b.step(nstep=int(0.5 / params[0].dt))
    sink = np.array([p.R for p in params]) - qpos[:, idx.root_qpos + 2]
    b.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
    start_q, start_v = [], []
    for p, v, depth in zip(params, variants, sink):
        sc = variant_scenario(scenario, v)
        mujoco.mj_resetData(base, scratch)
        rolling.set_state(base, scratch, p, idx, sc.zeta0, sc.zeta_dot0, p.R - depth)
        start_q.append(scratch.qpos.copy())
        start_v.append(scratch.qvel.copy())
    qpos[:] = np.stack(start_q)
    qvel[:] = np.stack(start_v)
    b.forward()

    p0 = params[0]
    R = np.array([p.R for p in params])
    D = np.array([p.D for p in params])
    lim = np.array([p.tau_max for p in params])
    dt = p0.dt
    sensor_cols = sensors.sensordata_columns(base)
    act = [mujoco.mj_name2id(base, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in model.ACTUATORS]

    n = int(round(scenario.duration_s / dt))
    fall_limit = math.radians(scenario.run["fall_limit_deg"])
    ref_fn = reference_trajectory(scenario)
    payload = scenario.payload
    k_payload = int(round(payload["t_s"] / dt)) if payload else -1
    body = mujoco.mj_name2id(base, mujoco.mjtObj.mjOBJ_BODY, model.BODY)

    x = vec.x0.copy() if isinstance(vec, _VectorBackstepping) else np.zeros((N, 0))
    active = np.ones(N, dtype=bool)
    status = np.array(["ok"] * N, dtype=object)
    t_end = np.full(N, n * dt)
    # estimator state (estimator.Estimator, vectorised)
    y = sd[:, sensor_cols]
    theta_prev_est = _yaw(y[:, 3:7])
    theta0 = np.array([variant_scenario(scenario, v).zeta0[0] for v in variants])
    turns_est = 2 * np.pi * np.round((theta0 - theta_prev_est) / (2 * np.pi))  # as estimator._nearest_turn
    offset_phi = 0.5 * (y[:, 7] + y[:, 8])
    offset_alpha = _pitch(y[:, 3:7])
    # truth state (MujocoPlant._observe, vectorised)
    r, qa = idx.root_dof, idx.root_qpos
    theta_prev = _yaw(qpos[:, qa + 3 : qa + 7])
    turns = np.array(
        [sc0 - tp for sc0, tp in zip([variant_scenario(scenario, v).zeta0[0] for v in variants], theta_prev)]
    )
    s_truth = np.array([variant_scenario(scenario, v).zeta0[1] for v in variants], dtype=float)
    v_prev = None
    final_zeta_dot = np.zeros((N, 3))
    expected_time = sim_time.copy()
    acc = _Accumulators(N)
    loop_start, step_s = time.perf_counter(), 0.0
    for k in range(n):
        t = k * dt
        if k == k_payload:  # the batch runs on these model objects
            for m in models:
                m.body_mass[body] *= payload["mass_factor"]
                m.body_inertia[body] *= payload["mass_factor"]
        qp = qpos[:, qa : qa + 7]
        qv = qvel[:, r : r + 6]
        th, al = _yaw(qp[:, 3:7]), _pitch(qp[:, 3:7])
        jump = th - theta_prev
        turns = turns - 2 * np.pi * (jump > np.pi) + 2 * np.pi * (jump < -np.pi)
        theta_prev = th
        v = np.cos(th) * qv[:, 0] + np.sin(th) * qv[:, 1]
        if v_prev is not None:
            s_truth = s_truth + 0.5 * (v_prev + v) * dt
        v_prev = v
        omega = -np.sin(al) * qv[:, 3] + np.cos(al) * qv[:, 5]
        zeta = np.stack([th + turns, s_truth, al], axis=1)
        zeta_dot = np.stack([omega, v, qv[:, 4]], axis=1)
        bad = active & (~np.isfinite(zeta.sum(1) + zeta_dot.sum(1)) | (sim_time < expected_time - 0.5 * dt))
        fell = active & ~bad & (np.abs(al) > fall_limit)
        for mask, label in ((bad, "diverged"), (fell, "fell")):
            status[mask] = label
            t_end[mask] = t
            active &= ~mask
        if not active.any():
            break
        # estimator
        y = sd[:, sensor_cols]
        th_w, al_e = _yaw(y[:, 3:7]), _pitch(y[:, 3:7])
        jump_e = th_w - theta_prev_est
        turns_est = turns_est - 2 * np.pi * (jump_e > np.pi) + 2 * np.pi * (jump_e < -np.pi)
        theta_prev_est = th_w
        mean_phi = 0.5 * (y[:, 7] + y[:, 8])
        s_est = R * (mean_phi - offset_phi) + R * (al_e - offset_alpha)
        v_est = R * 0.5 * (y[:, 9] + y[:, 10]) + R * y[:, 1]
        zh = np.stack([th_w + turns_est, s_est, al_e], axis=1)
        zdh = np.stack([-np.sin(al_e) * y[:, 0] + np.cos(al_e) * y[:, 2], v_est, y[:, 1]], axis=1)
        ref = ref_fn(t)
        tau1, tau2, x_dot = vec.output(zh, zdh, ref, x)
        blown = active & ~np.isfinite(tau1 + tau2)  # a diverging controller: end it before MuJoCo sees NaN
        status[blown], t_end[blown] = "diverged", t
        active &= ~blown
        tau1, tau2 = np.where(active, tau1, 0.0), np.where(active, tau2, 0.0)
        common, diff = 0.5 * R * tau2, R * tau1 / D
        tl, tr = common - diff, common + diff
        sat_l, sat_r = np.abs(tl) > lim, np.abs(tr) > lim
        tl, tr = np.clip(tl, -lim, lim), np.clip(tr, -lim, lim)
        if x.shape[1]:
            hold = (vec.freeze & (sat_l | sat_r)) | ~active  # frozen under saturation, or episode over
            x = np.where(hold[:, None], x, vec.project(x + dt * x_dot))
        final_zeta_dot = np.where(active[:, None], zeta_dot, final_zeta_dot)
        acc.add(t, zeta, ref, tl, tr, sat_l | sat_r, active)
        ctrl[:, act[0]] = np.where(active, tl, 0.0)
        ctrl[:, act[1]] = np.where(active, tr, 0.0)
        t0 = time.perf_counter()
        b.step(stage=mujoco.mjtStage.mjSTAGE_VEL)
        step_s += time.perf_counter() - t0
        expected_time = expected_time + dt
    if timings is not None:
        timings.update(loop_s=time.perf_counter() - loop_start, physics_s=step_s, sim_steps=N * n)
    out = acc.summaries(status, t_end, x, names, dt, final_zeta_dot)
    for o, c in zip(out, ctrls):
        o.update({"scenario": scenario.name, "plant": "mujoco", "controller": c.name})
    return out


def _yaw(q):
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _pitch(q):
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.arcsin(np.clip(2.0 * (w * y - x * z), -1.0, 1.0))


class _Accumulators:
    """Running versions of the metrics.summarize figures, so no trace is kept."""

    def __init__(self, n: int):
        self.max_tilt = np.zeros(n)
        self.last_outside = np.full(n, -1.0)  # time of the last sample outside the convergence tolerance
        self.late_tilt2 = np.zeros(n)
        self.late_head2 = np.zeros(n)
        self.late_count = np.zeros(n)
        self.peak_tau = np.zeros(n)
        self.tau2 = np.zeros(n)
        self.count = np.zeros(n)
        self.sat = np.zeros(n)

    def add(self, t, zeta, ref, tl, tr, saturated, active):
        tilt = np.degrees(np.abs(zeta[:, 2]))
        herr = zeta[:, 0] - ref.theta[0]
        a = active
        self.max_tilt = np.where(a, np.maximum(self.max_tilt, tilt), self.max_tilt)
        outside = a & ((tilt >= metrics.TILT_TOL_DEG) | (np.abs(herr) >= metrics.HEADING_TOL_RAD))
        self.last_outside = np.where(outside, t, self.last_outside)
        late = a & (t >= 10.0)
        self.late_tilt2 += np.where(late, tilt**2, 0.0)
        self.late_head2 += np.where(late, herr**2, 0.0)
        self.late_count += late
        self.peak_tau = np.where(a, np.maximum(self.peak_tau, np.maximum(np.abs(tl), np.abs(tr))), self.peak_tau)
        self.tau2 += np.where(a, tl**2 + tr**2, 0.0)
        self.count += a
        self.sat += a & saturated
        self._t_last = t

    def summaries(self, status, t_end, x, names, dt, zeta_dot) -> list[dict]:
        out = []
        for i in range(len(status)):
            ok = status[i] == "ok"
            t_c = None
            if ok:
                # the sample after the last one outside; none outside: 0; last sample outside: never
                if self.last_outside[i] < 0:
                    t_c = 0.0
                elif self.last_outside[i] < self._t_last:
                    t_c = float(self.last_outside[i] + dt)
            late = self.late_count[i]
            out.append(
                {
                    "status": status[i],
                    "fell": status[i] == "fell",
                    "t_end_s": float(t_end[i]),
                    "converged": t_c is not None and t_c <= metrics.CONVERGE_BY_S,
                    "t_converge_s": t_c,
                    "max_abs_tilt_deg": float(self.max_tilt[i]),
                    "rms_tilt_deg_after_10s": float(np.sqrt(self.late_tilt2[i] / late)) if late else float("nan"),
                    "rms_heading_err_rad_after_10s": float(np.sqrt(self.late_head2[i] / late))
                    if late
                    else float("nan"),
                    "peak_wheel_torque_nm": float(self.peak_tau[i]),
                    "rms_wheel_torque_nm": float(np.sqrt(self.tau2[i] / (2 * self.count[i]))) if self.count[i] else 0.0,
                    "saturation_fraction": float(self.sat[i] / self.count[i]) if self.count[i] else 0.0,
                    "final_estimates": {nm: float(val) for nm, val in zip(names, x[i])},
                    "final_speed_m_s": float(zeta_dot[i, 1]),
                }
            )
        return out
