"""Fit a robot's physical parameters to its recorded run by multiple shooting (docs/identify.md).

The run is cut into short windows. Each window starts from the state its own first sensor sample
gives (tilt and heading from the IMU's quaternion, body rates from the gyro, wheel angles and rates
from the encoders, forward speed from rolling without slip), corrected by four fitted numbers of
its own (tilt, tilt rate, speed, yaw rate), is replayed open loop through MuJoCo with the recorded
wheel torques, and its sensors are compared with the recorded ones. A balancing robot is unstable
open loop: one replay of a whole run drifts off within half a second for any parameter error, and
has no useful minimum (docs/identify.md); short windows keep the residual smooth in the parameters,
and fitting their start states keeps sensor noise in a start state from biasing the parameters
(with start states taken as measured, M came out 5 % low, outside its interval).

What is mujoco.sysid's and what is ours (docs/identify.md says why):
  - sysid's: the parameters, their bounds and their MJCF writers (sysid.Parameter, ParameterDict,
    modifiers on an MjSpec: wipmj/identify/parameters.py).
  - ours, on scipy.optimize.least_squares: sysid cannot fit a window's start state (its initial
    states are data, its parameters write an MjSpec) nor tell the optimiser that a window's start
    moves only that window's residuals; scipy's trust-region solver takes that sparsity, so a
    Jacobian costs p + 5 batched rollouts whatever the number of windows. sysid.build_residual_fn
    would also compile one model per finite-difference column per window, resample the held
    commands linearly (shifting some windows by a step) and weight sensors by their signal's norm;
    ours compiles once per column, holds the commands, and weights each sensor group by its RMS
    residual (feasible weighted least squares, two passes).
  - The interval used for verdicts: the cluster-robust (sandwich) covariance with windows as
    clusters, (J'J)^-1 (sum_w J_w' r_w r_w' J_w) (J'J)^-1 scaled by K/(K-p), Student t on K - p
    degrees of freedom. The pooled one (white residuals of one variance, sysid.calculate_intervals'
    model) is reported beside it and is 10-20x narrower than the truth's spread (docs/identify.md).
"""

from __future__ import annotations

import dataclasses
import math
import os

import mujoco
import mujoco.rollout
import numpy as np
from mujoco import sysid
from scipy import optimize, signal, sparse, stats

from wipmj.identify.recording import GROUPS, Recording
from wipmj.robot import sensors as sensor_layout
from wipmj.robot.model import ACTUATORS, extract_params
from wipmj.robot.rolling import Indices, rolling_jacobian, yaw_pitch

FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS
WINDOW_S = 0.25  # window length: short against the open-loop drift (docs/identify.md)
SMOOTH_S = 0.02  # the start states' sensor smoothing span (Savitzky-Golay, quadratic)
IDENTIFIABLE_REL = 0.5  # a parameter whose 95 % interval half-width exceeds this share of its value is not identifiable


class FitError(RuntimeError):
    """A fit that did not converge, or a recording the base model cannot replay."""


@dataclasses.dataclass
class Windows:
    """The windows of one or more recordings, ready for a batched rollout."""

    starts: np.ndarray  # (K, nstate) FULLPHYSICS start states
    controls: np.ndarray  # (K, nstep, nu) wheel torques per physics step (zero-order hold)
    measured: np.ndarray  # (K, W, 14) the recorded sensors of the window's samples
    times: np.ndarray  # (K, W) their times [s]
    rolling: np.ndarray  # (K, nv, 3) qvel = rolling[w] @ [omega, v, alpha_dot] at the window's start
    sub: int  # physics steps per recorded sample
    groups: tuple[str, ...]  # the sensor groups compared

    @property
    def count(self) -> int:
        return len(self.starts)


def steps_per_sample(rec: Recording, model: mujoco.MjModel) -> int:
    ratio = rec.period_s / model.opt.timestep
    sub = round(ratio)
    if sub < 1 or abs(ratio - sub) > 1e-3 * ratio:
        raise FitError(
            f"{rec.source}: sample period {rec.period_s:g} s is not a whole number of the model's "
            f"{model.opt.timestep:g} s steps; expected a log at the physics rate or a whole fraction of it"
        )
    return sub


def _smoothed(y: np.ndarray, period_s: float) -> np.ndarray:
    """The sensors smoothed over SMOOTH_S (none below 5 samples): start states from less noise."""
    n = int(round(SMOOTH_S / period_s)) | 1
    return signal.savgol_filter(y, n, 2, axis=0) if n >= 5 and len(y) > n else y


def rest_height(model: mujoco.MjModel) -> float:
    """The axle's height standing upright at rest: R less the soft contact's sink (~0.07 mm for
    models/wip.xml), so that a window does not start with the robot dropping onto its wheels. Held
    upright and still but free to move vertically, it settles as the contact's critically damped
    spring-damper does (solref's time constant, 0.02 s by default)."""
    data = mujoco.MjData(model)
    idx = Indices(model)
    q, z = idx.root_qpos, idx.root_dof + 2
    data.qpos[q + 2] = extract_params(model).R
    for _ in range(int(0.5 / model.opt.timestep)):
        mujoco.mj_step(model, data)
        data.qpos[q + 3 : q + 7] = (1.0, 0.0, 0.0, 0.0)
        vz = data.qvel[z]
        data.qvel[:] = 0.0
        data.qvel[z] = vz
    return float(data.qpos[q + 2])


def start_state(model: mujoco.MjModel, data: mujoco.MjData, y: np.ndarray, t: float, height: float) -> np.ndarray:
    """The FULLPHYSICS state a sensor vector gives a robot rolling on flat ground (axle at `height`)."""
    p = extract_params(model)
    idx = Indices(model)
    quat = y[sensor_layout.QUAT] / np.linalg.norm(y[sensor_layout.QUAT])
    theta, alpha = yaw_pitch(quat)
    gyro, enc, enc_vel = y[sensor_layout.GYRO], y[sensor_layout.ENC_POS], y[sensor_layout.ENC_VEL]
    # the estimator's zeta_dot (estimator.py), and the velocities rolling without slip gives it: the
    # gyro and encoders measured separately disagree by their noise, which would start a window slipping
    sa, ca = math.sin(alpha), math.cos(alpha)
    zeta_dot = (-sa * gyro[0] + ca * gyro[2], p.R * (0.5 * (enc_vel[0] + enc_vel[1]) + gyro[1]), gyro[1])
    mujoco.mj_resetData(model, data)
    q = idx.root_qpos
    data.qpos[q : q + 3] = (0.0, 0.0, height)
    data.qpos[q + 3 : q + 7] = quat
    for i in range(2):
        data.qpos[idx.wheel_qpos[i]] = enc[i]
    data.qvel[:] = rolling_jacobian(p, idx, model.nv, theta, alpha) @ np.array(zeta_dot)
    data.time = t
    out = np.empty(mujoco.mj_stateSize(model, FULLPHYSICS))
    mujoco.mj_getState(model, data, out, FULLPHYSICS)
    return out


# The sensor groups compared by default. The accelerometer is left out: it sees the soft contact's
# vertical oscillation (the wheels sink ~0.07 mm), whose state no sensor gives a window's start, and
# with it the CoM height came out 2.4 % low on a noisy log (0.3 % without; docs/identify.md).
COMPARED = ("gyro", "quat", "enc_pos", "enc_vel")


def cut_windows(
    recordings: list[Recording], model: mujoco.MjModel, window_s: float = WINDOW_S, compared=COMPARED
) -> Windows:
    unknown = [g for g in compared if g not in GROUPS]
    if unknown:
        raise FitError(f"unknown sensor group {unknown[0]!r}; expected some of {', '.join(GROUPS)}")
    missing = [g for g in compared if not all(g in r.groups for r in recordings)]
    if missing:
        raise FitError(
            f"{missing[0]} is not recorded in every log; compare only what is ({', '.join(recordings[0].groups)})"
        )
    groups = tuple(g for g in GROUPS if g in compared)
    subs = {steps_per_sample(r, model) for r in recordings}
    if len(subs) > 1:
        raise FitError(f"the logs are sampled at different rates ({sorted(subs)} physics steps per sample)")
    sub = subs.pop()
    period = recordings[0].period_s
    w = int(round(window_s / period))
    if w < 3:
        raise FitError(f"a {window_s:g} s window holds {w} samples at {1 / period:g} Hz; expected at least 3")
    data = mujoco.MjData(model)
    height = rest_height(model)
    # the log's torques are the wheels'; an actuator's control is its torque before the gear (engine.py)
    gear = np.array([model.actuator(a).gear[0] for a in ACTUATORS])
    p, idx = extract_params(model), Indices(model)
    starts, controls, measured, times, rolling = [], [], [], [], []
    for rec in recordings:
        smooth = _smoothed(rec.sensors, rec.period_s)
        for k0 in range(0, len(rec.t) - w + 1, w):
            starts.append(start_state(model, data, smooth[k0], rec.t[k0], height))
            quat = starts[-1][1 + idx.root_qpos + 3 : 1 + idx.root_qpos + 7]
            rolling.append(rolling_jacobian(p, idx, model.nv, *yaw_pitch(quat)))
            # sample j's torque is held for its `sub` steps; the window's last sample needs only its first
            controls.append(np.repeat(rec.torque[k0 : k0 + w] / gear, sub, axis=0)[: (w - 1) * sub + 1])
            measured.append(rec.sensors[k0 : k0 + w])
            times.append(rec.t[k0 : k0 + w])
    if len(starts) < 2:
        raise FitError(f"the logs hold {len(starts)} window(s) of {window_s:g} s; a fit needs at least 2")
    return Windows(
        np.array(starts), np.array(controls), np.array(measured), np.array(times), np.array(rolling), sub, groups
    )  # fmt: skip


START = ("alpha", "alpha_dot", "v", "omega")  # each window's fitted start-state corrections [rad, rad/s, m/s, rad/s]


class Residual:
    """r(x), x = [the physical parameters, then each window's START corrections]: every window's
    replayed minus recorded sensors from sample 1 on (sample 0 is the start state itself), each
    sensor group divided by its noise scale."""

    def __init__(self, spec: mujoco.MjSpec, params: sysid.ParameterDict, windows: Windows, threads: int | None = None):
        self.spec, self.params, self.win = spec, params, windows
        model = spec.compile()
        self.columns = sensor_layout.sensordata_columns(model)
        self.threads = threads or min(os.cpu_count() or 1, 8)
        self.datas = [mujoco.MjData(model) for _ in range(self.threads)]
        self.mask = np.zeros(sensor_layout.SIZE, bool)
        for g in windows.groups:
            self.mask[GROUPS[g][0]] = True
        self.scale = np.ones(sensor_layout.SIZE)  # per column: 1 / the group's noise scale
        # how a start correction moves the state: qvel += rolling[w] [omega, v, alpha_dot] (rolling
        # without slip), and a tilt correction turns the quaternion about the body's y axis
        self.quat = 1 + Indices(model).root_qpos + 3
        self.qvel = 1 + model.nq
        self.n_phys = len(params.as_vector())

    def starts(self, corrections: np.ndarray) -> np.ndarray:
        """The windows' start states with corrections (K, 4) applied."""
        out = self.win.starts.copy()
        d = corrections
        half = 0.5 * d[:, 0]
        qy = np.stack([np.cos(half), np.zeros_like(half), np.sin(half), np.zeros_like(half)], axis=1)
        for w in range(len(out)):
            q = out[w, self.quat : self.quat + 4].copy()
            mujoco.mju_mulQuat(out[w, self.quat : self.quat + 4], q, qy[w])
        out[:, self.qvel : self.qvel + self.win.rolling.shape[1]] += np.einsum(
            "wij,wj->wi", self.win.rolling, d[:, [3, 2, 1]]
        )
        return out

    def model(self, x_phys: np.ndarray) -> mujoco.MjModel:
        self.params.update_from_vector(np.array(x_phys, dtype=float))  # a copy: Parameter.value would alias x
        for p in self.params.parameters.values():  # frozen ones too: the spec keeps whatever was last written
            p.modifier(self.spec, p)
        return self.spec.compile()

    def predicted(self, x: np.ndarray) -> np.ndarray:
        """(K, W, 14): every window replayed from its corrected start on the model of x."""
        model = self.model(x[: self.n_phys])
        starts = self.starts(x[self.n_phys :].reshape(-1, len(START)))
        _, sens = mujoco.rollout.rollout([model] * len(starts), self.datas, starts, self.win.controls)
        return sens[:, :: self.win.sub][:, :, self.columns]

    def errors(self, predicted: np.ndarray) -> np.ndarray:
        """(K, W-1, compared columns): scaled predicted - measured, samples 1.. of each window."""
        e = (predicted - self.win.measured)[:, 1:, :] * self.scale
        return e[..., self.mask]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.errors(self.predicted(x)).ravel()

    def sparsity(self):
        """Which residuals each parameter moves: physical ones all, a window's corrections its own."""
        K = self.win.count
        rows_per = self.errors(self.win.measured).shape[1] * int(self.mask.sum())
        n = K * rows_per
        S = sparse.lil_matrix((n, self.n_phys + K * len(START)), dtype=np.int8)
        S[:, : self.n_phys] = 1
        for w in range(K):
            S[w * rows_per : (w + 1) * rows_per, self.n_phys + w * len(START) : self.n_phys + (w + 1) * len(START)] = 1
        return S.tocsr(), rows_per

    def reweight(self, x: np.ndarray) -> dict[str, float]:
        """Set each group's scale to 1 / its RMS error at x (noise scale by the fit's own residual)."""
        e = (self.predicted(x) - self.win.measured)[:, 1:]
        rms = {}
        for g in self.win.groups:
            cols = GROUPS[g][0]
            rms[g] = float(np.sqrt(np.mean(e[..., cols] ** 2)))
            self.scale[cols] = 1.0 / max(rms[g], 1e-12)
        return rms


@dataclasses.dataclass
class Estimate:
    names: list[str]
    initial: np.ndarray
    value: np.ndarray
    half_width: np.ndarray  # 95 % interval half-width, window-clustered (ours)
    half_width_pooled: np.ndarray  # white, pooled residuals (sysid.calculate_intervals' assumption)
    sensitivity: np.ndarray  # RMS change of the scaled residual per 1 % change of the parameter
    identifiable: np.ndarray  # bool
    rms_before: dict[str, float]
    rms_after: dict[str, float]
    evaluations: int
    converged: bool
    message: str
    x_before: np.ndarray  # the full vectors (physical, start corrections), for the figures
    x_after: np.ndarray


def intervals(J, r: np.ndarray, n_phys: int, rows_per: int, alpha: float = 0.05):
    """95 % half-widths of the physical parameters: (window-clustered sandwich, pooled white)."""
    n, P = J.shape
    K = n // rows_per
    A = (J.T @ J).toarray() if sparse.issparse(J) else J.T @ J
    # a parameter the residual does not move (a zero column: the ground friction of a run that never
    # slips) has no interval; the others are inverted without it
    seen = np.diag(A) > 1e-18 * max(float(np.diag(A).max()), 1e-300)
    Ainv = np.zeros_like(A)
    try:
        Ainv[np.ix_(seen, seen)] = np.linalg.inv(A[np.ix_(seen, seen)])
    except np.linalg.LinAlgError:
        return np.full(n_phys, np.inf), np.full(n_phys, np.inf)
    Jr = J.multiply(r[:, None]).tocsr() if sparse.issparse(J) else J * r[:, None]
    cluster = sparse.csr_matrix((np.ones(n), (np.repeat(np.arange(K), rows_per), np.arange(n))), shape=(K, n))
    score = np.asarray((cluster @ Jr).todense() if sparse.issparse(Jr) else cluster @ Jr)  # (K, P): J_w' r_w
    dof = max(K - n_phys, 1)
    sandwich = (Ainv @ (score.T @ score) @ Ainv)[:n_phys, :n_phys] * K / dof
    pooled = (Ainv * (r @ r) / max(n - P, 1))[:n_phys, :n_phys]
    out = []
    blind = ~seen[:n_phys]
    for cov, t in ((sandwich, stats.t.ppf(1 - alpha / 2, dof)), (pooled, stats.t.ppf(1 - alpha / 2, max(n - P, 1)))):
        var = np.diag(cov)
        out.append(np.where(np.isfinite(var) & (var >= 0) & ~blind, np.sqrt(np.abs(var)) * t, np.inf))
    return out[0], out[1]


def _solve(residual: Residual, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray, max_evals: int, tol: float = 1e-10):
    S, _ = residual.sparsity()
    n = len(x0) - residual.n_phys
    scale = np.r_[np.maximum(np.abs(x0[: residual.n_phys]), 1e-3 * (hi - lo)[: residual.n_phys]), np.full(n, 1e-2)]
    return optimize.least_squares(
        residual, x0, jac_sparsity=S, bounds=(lo, hi), x_scale=scale, method="trf", tr_solver="lsmr",
        diff_step=1e-6, max_nfev=max_evals, xtol=tol, ftol=tol, gtol=tol,
    )  # fmt: skip


def _sensitivity(J, x: np.ndarray, p: int) -> np.ndarray:
    """RMS change of the scaled residual per 1 % change of each of the first p parameters."""
    cols = J[:, :p]
    mean_square = np.asarray(cols.multiply(cols).mean(axis=0)).ravel() if sparse.issparse(cols) else (cols**2).mean(0)
    return np.sqrt(mean_square) * 0.01 * np.abs(x[:p])


def fit(
    spec: mujoco.MjSpec,
    params: sysid.ParameterDict,
    windows: Windows,
    max_evals: int = 400,  # per solve; a refit after a parameter is dropped took 184 (the blind test's)
    threads: int | None = None,
    progress=None,
) -> tuple[Estimate, Residual]:
    """Fit `params` (sysid.ParameterDict over spec) and each window's start corrections; a parameter
    found not identifiable goes back to its initial value and the rest are fitted again without it."""
    say = progress or (lambda _msg: None)
    names = list(params.keys())
    initial = params.as_vector().copy()
    n_start = windows.count * len(START)
    residual = Residual(spec, params, windows, threads)
    x_before = np.r_[initial, np.zeros(n_start)]
    rms_before = residual.reweight(x_before)
    free = list(names)
    dropped: dict[str, tuple] = {}  # a not-identifiable parameter's (half-width, pooled, sensitivity) when fitted
    x = x_before.copy()
    evaluations = 0
    while True:
        lo_p, hi_p = params.get_bounds()
        lo, hi = np.r_[lo_p, np.full(n_start, -np.inf)], np.r_[hi_p, np.full(n_start, np.inf)]
        # noise scales: each group's RMS error at the start, then again at the first fit (feasible weighted LS)
        for attempt in (1, 2):
            say(f"fitting {', '.join(free)} and {windows.count} windows' start states (pass {attempt} of 2)")
            # the first pass only sets the noise scales: a loose tolerance is enough
            result = _solve(residual, np.clip(x, lo, hi), lo, hi, max_evals, 1e-4 if attempt == 1 else 1e-10)
            x, evaluations = result.x, evaluations + result.nfev
            if attempt == 1:
                residual.reweight(x)
        _, rows_per = residual.sparsity()
        half, pooled = intervals(result.jac, result.fun, residual.n_phys, rows_per)
        ident = np.isfinite(half) & (half <= IDENTIFIABLE_REL * np.abs(x[: residual.n_phys]))
        if ident.all() or not ident.any():
            break
        # the not-identifiable ones back to their initial value, frozen; the others fitted again
        for name, ok in zip(free, ident):
            if not ok:
                params[name].value[:] = initial[names.index(name)]
                params[name].frozen = True
        say(f"not identifiable from this log: {', '.join(n for n, ok in zip(free, ident) if not ok)}")
        first = dict(zip(free, zip(half, pooled, x)))
        dropped.update(
            {
                n: (h, q, sv)
                for n, h, q, sv, ok in zip(free, half, pooled, _sensitivity(result.jac, x, len(free)), ident)
                if not ok
            }
        )
        free = [n for n, ok in zip(free, ident) if ok]
        x = np.r_[[x[list(first).index(n)] for n in free], x[residual.n_phys :]]
        residual.n_phys = len(free)
    sens = _sensitivity(result.jac, x, len(free))
    value, half_all, pooled_all, sens_all = (
        initial.copy(),
        np.full(len(names), np.inf),
        np.full(len(names), np.inf),
        np.zeros(len(names)),
    )
    ident_all = np.zeros(len(names), bool)
    for j, name in enumerate(free):
        i = names.index(name)
        ident_all[i] = np.isfinite(half[j]) and half[j] <= IDENTIFIABLE_REL * abs(x[j])
        half_all[i], pooled_all[i], sens_all[i] = half[j], pooled[j], sens[j]
        value[i] = x[j] if ident_all[i] else initial[i]
    for name, (h, q, sv) in dropped.items():  # shown as fitted, reported at its initial value
        i = names.index(name)
        half_all[i], pooled_all[i], sens_all[i] = h, q, sv
    for name in names:  # every parameter written into the spec at its reported value
        params[name].frozen = False
        params[name].value[:] = value[names.index(name)]
    residual.n_phys = len(names)
    x_after = np.r_[value, x[len(free) :]]
    rms_after = residual.reweight(x_after)
    estimate = Estimate(
        names, initial, value, half_all, pooled_all, sens_all, ident_all, rms_before, rms_after,
        evaluations, bool(result.success), str(result.message), x_before, x_after,
    )  # fmt: skip
    return estimate, residual
