"""Summary figures of an episode (the keys of ``wipmj run --json``)."""

from __future__ import annotations

import math

import numpy as np

from wipmj.runner import Episode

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


def summarize(ep: Episode) -> dict:
    """All headline metrics of one episode (JSON-ready)."""
    t_c = time_to_converge(ep)
    tilt_deg = np.degrees(ep.truth[:, 2])
    heading_err = ep.truth[:, 0] - ep.reference[:, 0]
    late = ep.t >= 10.0
    est_err = ep.estimate - ep.truth
    final = ep.truth[-1] if ep.n else np.full(6, np.nan)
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
        "max_abs_tilt_deg": float(np.abs(tilt_deg).max()) if ep.n else float("nan"),
        "rms_tilt_deg_after_10s": _rms(tilt_deg[late]),
        "rms_heading_err_rad_after_10s": _rms(heading_err[late]),
        "peak_wheel_torque_nm": float(np.abs(ep.tau_wheels).max()) if ep.n else 0.0,
        "rms_wheel_torque_nm": _rms(ep.tau_wheels.ravel()),
        "saturation_fraction": float(ep.saturated.any(axis=1).mean()) if ep.n else 0.0,
        "estimator_rms_err": {name: _rms(est_err[:, i]) for i, name in enumerate(STATE_NAMES)},
        "final_estimates": {name: float(v) for name, v in zip(ep.estimate_names, ep.estimates[-1])} if ep.n else {},
        "final_speed_m_s": float(v_end),
        "final_distance_m": float(final[1]),
        "turn_radius_m": float(abs(v_end / omega_end)) if abs(omega_end) > 1e-6 else math.inf,
    }


def format_summary(m: dict) -> str:
    """Human-readable summary lines."""
    t_c = m["t_converge_s"]
    lines = [
        f"{m['scenario']} on {m['plant']} with {m['controller']}: {m['status']}"
        + (f" at t = {m['t_end_s']:.2f} s" if m["status"] != "ok" else "")
        + (f" ({m['error']})" if m.get("error") else ""),
        f"  converged (|alpha| < {TILT_TOL_DEG} deg and |theta - theta_d| < {HEADING_TOL_RAD} rad by "
        f"{CONVERGE_BY_S:.0f} s): {'yes' if m['converged'] else 'no'}"
        + (f", from t = {t_c:.2f} s" if t_c is not None else ""),
        f"  max |alpha| {m['max_abs_tilt_deg']:.2f} deg; after 10 s: RMS alpha {m['rms_tilt_deg_after_10s']:.4f} deg, "
        f"RMS heading error {m['rms_heading_err_rad_after_10s']:.5f} rad",
        f"  wheel torque peak {m['peak_wheel_torque_nm']:.2f} N m, RMS {m['rms_wheel_torque_nm']:.2f} N m, "
        f"saturated {100 * m['saturation_fraction']:.1f} % of steps",
        f"  final speed {m['final_speed_m_s']:.3f} m/s, distance {m['final_distance_m']:.2f} m, "
        f"turn radius {m['turn_radius_m']:.2f} m (nothing in the paper's scheme controls v)",
        "  estimator RMS error: " + ", ".join(f"{k} {v:.2e}" for k, v in m["estimator_rms_err"].items()),
    ]
    if m["final_estimates"]:
        lines.append("  final estimates: " + ", ".join(f"{k} {v:.4g}" for k, v in m["final_estimates"].items()))
    return "\n".join(lines)
