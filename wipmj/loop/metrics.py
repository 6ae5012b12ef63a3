"""Summary figures of an episode (the keys of ``wipmj run --json``)."""

from __future__ import annotations

import math

import numba
import numpy as np

from wipmj.loop.episode import Episode

TILT_TOL_DEG = 0.5  # converged: |alpha| below this ...
HEADING_TOL_RAD = 0.01  # ... and |theta - theta_d| below this, for the rest of the episode
CONVERGE_BY_S = 5.0  # ... from at most this time on
STATE_NAMES = ("theta", "s", "alpha", "omega", "v", "alpha_dot")


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


def within_tolerance(ep: Episode) -> np.ndarray:
    """Per sample: |alpha| < 0.5 deg and |theta - theta_d| < 0.01 rad."""
    return (np.abs(np.degrees(ep.truth[:, 2])) < TILT_TOL_DEG) & (
        np.abs(ep.truth[:, 0] - ep.reference[:, 0]) < HEADING_TOL_RAD
    )


def time_to_converge(ep: Episode) -> float | None:
    """Earliest t after which the tolerances hold to the end of the episode."""
    if ep.status != "ok" or ep.n == 0:
        return None
    inside = within_tolerance(ep)
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    return 0.0 if len(outside) == 0 else float(ep.t[outside[-1] + 1])


# Running's accumulators (one float array, so one compiled pass over a block updates them all).
A_MAX_TILT, A_LATE_N, A_LATE_TILT_SQ, A_LATE_HEADING_SQ, A_PEAK, A_TORQUE_SQ, A_SAT, A_LAST_OUT, A_LAST_IN = range(9)
A_EST = 9  # 6 estimator error sums of squares follow


@numba.njit(cache=True, nogil=True)
def _take_in(truth, reference, tau, saturated, estimate, k0, dt, acc):
    """One pass over a block's rows (steps k0, k0 + 1, ...): the same definitions as summarize_arrays."""
    for i in range(truth.shape[0]):
        tilt = np.degrees(truth[i, 2])
        heading = truth[i, 0] - reference[i, 0]
        inside = abs(tilt) < TILT_TOL_DEG and abs(heading) < HEADING_TOL_RAD
        if not inside:
            acc[A_LAST_OUT] = k0 + i
        acc[A_LAST_IN] = 1.0 if inside else 0.0
        if (k0 + i) * dt >= 10.0:
            acc[A_LATE_N] += 1.0
            acc[A_LATE_TILT_SQ] += tilt * tilt
            acc[A_LATE_HEADING_SQ] += heading * heading
        if abs(tilt) > acc[A_MAX_TILT] or tilt != tilt:  # a NaN stays
            acc[A_MAX_TILT] = abs(tilt)
        for j in range(2):
            u = tau[i, j]
            if abs(u) > acc[A_PEAK] or u != u:
                acc[A_PEAK] = abs(u)
            acc[A_TORQUE_SQ] += u * u
        if saturated[i, 0] > 0.5 or saturated[i, 1] > 0.5:
            acc[A_SAT] += 1.0
        for j in range(6):
            e = estimate[i, j] - truth[i, j]
            acc[A_EST + j] += e * e


class Running:
    """The figures of summarize_arrays(), taken in block by block as the episode runs, so a run of any
    length needs none of its arrays (runner.run_episode feeds it). Same definitions as
    summarize_arrays; tests/test_runner_memory.py and tests/test_metrics.py check the two agree."""

    def __init__(self, dt: float):
        self.dt = dt
        self.n = 0
        self.acc = np.zeros(A_EST + 6)
        self.acc[A_MAX_TILT], self.acc[A_LAST_OUT] = -math.inf, -1.0
        self.final_truth = np.full(6, np.nan)
        self.final_estimates = None

    def update(self, rec: dict, k0: int) -> None:
        """Take in the block of steps k0, k0 + 1, ... (rec: the runner's arrays of that block)."""
        truth = rec["truth"]
        if len(truth) == 0:
            return
        _take_in(truth, rec["reference"], rec["tau_wheels"], rec["saturated"], rec["estimate"], k0, self.dt, self.acc)
        self.final_truth = truth[-1].copy()
        self.final_estimates = rec["estimates"][-1].copy()
        self.n += len(truth)

    def result(self, ep: Episode) -> dict:
        """summarize()'s dict, for the episode the blocks came from."""
        n, acc = self.n, self.acc
        t_c = None
        if ep.status == "ok" and n and acc[A_LAST_IN]:
            # on the step grid, without k * dt's float noise (1898 * 0.001 = 1.8980000000000001)
            t_c = round((int(acc[A_LAST_OUT]) + 1) * self.dt, 9) if acc[A_LAST_OUT] >= 0 else 0.0

        def rms(sq, count):
            return math.sqrt(sq / count) if count else float("nan")

        late = int(acc[A_LATE_N])
        return _summary(
            ep,
            t_c,
            max_tilt=float(acc[A_MAX_TILT]) if n else float("nan"),
            rms_tilt_late=rms(acc[A_LATE_TILT_SQ], late),
            rms_heading_late=rms(acc[A_LATE_HEADING_SQ], late),
            peak=float(acc[A_PEAK]),
            rms_torque=rms(acc[A_TORQUE_SQ], 2 * n),
            saturation=acc[A_SAT] / n if n else 0.0,
            est_rms=[rms(v, n) for v in acc[A_EST:]],
            final=self.final_truth,
            final_estimates=self.final_estimates if n else None,
        )


def summarize(ep: Episode) -> dict:
    """All headline metrics of one episode (JSON-ready): as the runner took them in, or from the
    episode's arrays when it has no running summary."""
    return ep.running.result(ep) if ep.running is not None else summarize_arrays(ep)


def summarize_arrays(ep: Episode) -> dict:
    """All headline metrics of one episode, from its arrays (every step)."""
    t_c = time_to_converge(ep)
    tilt_deg = np.degrees(ep.truth[:, 2])
    heading_err = ep.truth[:, 0] - ep.reference[:, 0]
    late = ep.t >= 10.0
    est_err = ep.estimate - ep.truth
    return _summary(
        ep,
        t_c,
        max_tilt=float(np.abs(tilt_deg).max()) if ep.n else float("nan"),
        rms_tilt_late=_rms(tilt_deg[late]),
        rms_heading_late=_rms(heading_err[late]),
        peak=float(np.abs(ep.tau_wheels).max()) if ep.n else 0.0,
        rms_torque=_rms(ep.tau_wheels.ravel()),
        saturation=float(ep.saturated.any(axis=1).mean()) if ep.n else 0.0,
        est_rms=[_rms(est_err[:, i]) for i in range(6)],
        final=ep.truth[-1] if ep.n else np.full(6, np.nan),
        final_estimates=ep.estimates[-1] if ep.n else None,
    )


def _summary(ep, t_c, *, max_tilt, rms_tilt_late, rms_heading_late, peak, rms_torque, saturation, est_rms, final,
             final_estimates) -> dict:  # fmt: skip
    omega_end, v_end = final[3], final[4]
    return {
        "scenario": ep.scenario,
        "plant": ep.plant,
        "controller": ep.controller,
        "status": ep.status,
        "error": ep.error or None,
        "fell": ep.status == "fell",
        "t_end_s": ep.t_end_s,
        "converged": t_c is not None and t_c <= CONVERGE_BY_S,
        "t_converge_s": t_c,
        "max_abs_tilt_deg": max_tilt,
        "rms_tilt_deg_after_10s": rms_tilt_late,
        "rms_heading_err_rad_after_10s": rms_heading_late,
        "peak_wheel_torque_nm": peak,
        "rms_wheel_torque_nm": rms_torque,
        "saturation_fraction": saturation,
        "estimator_rms_err": dict(zip(STATE_NAMES, est_rms)),
        "final_estimates": {}
        if final_estimates is None
        else {n: float(v) for n, v in zip(ep.estimate_names, final_estimates)},
        "final_speed_m_s": float(v_end),
        "final_distance_m": float(final[1]),
        "turn_radius_m": float(abs(v_end / omega_end)) if abs(omega_end) > 1e-6 else math.inf,
        "randomised": dict(ep.randomised),  # the scenario's [randomise] values of this episode (wipmj/randomise.py)
    }


def format_summary(m: dict) -> str:
    """Human-readable summary lines: after an error or a divergence, only what is known up to it; a
    quantity that needs more of the episode than it ran (RMS after 10 s) says so instead of nan."""
    t_c = m["t_converge_s"]
    head = (
        f"{m['scenario']} on {m['plant']} with {m['controller']}: {m['status']}"
        + (f" at t = {m['t_end_s']:.2f} s" if m["status"] != "ok" else "")
        + (f" ({m['error']})" if m.get("error") else "")
    )
    if m["status"] in ("error", "diverged"):
        why = {"error": "the controller raised (--traceback shows where)"}.get(m["status"]) or (
            "the controller's torque was not finite" if m.get("error") else "the state was no longer finite"
        )
        return f"{head}\n  the episode stopped: {why}; max |alpha| up to then {m['max_abs_tilt_deg']:.2f} deg"
    late = (
        f"RMS alpha {m['rms_tilt_deg_after_10s']:.4f} deg, "
        f"RMS heading error {m['rms_heading_err_rad_after_10s']:.3g} rad"
        if math.isfinite(m["rms_tilt_deg_after_10s"])
        else "none (the episode is shorter than 10 s)"
    )
    turning = (
        f"turn radius {m['turn_radius_m']:.2f} m" if math.isfinite(m["turn_radius_m"]) else "not turning at the end"
    )
    lines = [
        head,
        f"  converged (|alpha| < {TILT_TOL_DEG} deg and |theta - theta_d| < {HEADING_TOL_RAD} rad by "
        f"{CONVERGE_BY_S:.0f} s): {'yes' if m['converged'] else 'no'}"
        + (f", from t = {t_c:.2f} s" if t_c is not None else ""),
        f"  max |alpha| {m['max_abs_tilt_deg']:.2f} deg; after 10 s: {late}",
        f"  wheel torque peak {m['peak_wheel_torque_nm']:.2f} N m, RMS {m['rms_wheel_torque_nm']:.2f} N m, "
        f"saturated {100 * m['saturation_fraction']:.1f} % of steps",
        f"  final speed {m['final_speed_m_s']:.3f} m/s, distance {m['final_distance_m']:.2f} m, {turning}",
        "  estimator RMS error: " + ", ".join(f"{k} {v:.2e}" for k, v in m["estimator_rms_err"].items()),
    ]
    if m.get("randomised"):
        lines.append("  randomised: " + ", ".join(f"{k} {v:.4g}" for k, v in m["randomised"].items()))
    if m["final_estimates"]:
        lines.append("  final estimates: " + ", ".join(f"{k} {v:.4g}" for k, v in m["final_estimates"].items()))
    return "\n".join(lines)
