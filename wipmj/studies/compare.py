"""Differences over time between two episodes of the same closed loop (analytic model vs physics)."""

from __future__ import annotations

import numpy as np

from wipmj.loop.episode import Episode

# A model stops predicting the experiment once it differs by more than the success criterion
# itself (metrics.TILT_TOL_DEG, metrics.HEADING_TOL_RAD) or by 0.1 m/s in speed.
DIVERGENCE_BOUNDS = {"alpha_deg": 0.5, "theta_rad": 0.01, "v_m_s": 0.1}


def gap(physics: Episode, model: Episode) -> dict:
    """RMS and max differences of alpha, theta, v, s and the wheel torques; divergence time [s].

    Compared over the common time span; an episode that ended early (fall) limits the span.
    """
    n = min(physics.n, model.n)
    if n == 0:
        return {"n": 0, "t_span_s": 0.0, "divergence_time_s": 0.0}
    a, b = physics, model
    diffs = {
        "alpha_deg": np.degrees(a.truth[:n, 2] - b.truth[:n, 2]),
        "theta_rad": a.truth[:n, 0] - b.truth[:n, 0],
        "v_m_s": a.truth[:n, 4] - b.truth[:n, 4],
        "s_m": a.truth[:n, 1] - b.truth[:n, 1],
        "tau_l_nm": a.tau_wheels[:n, 0] - b.tau_wheels[:n, 0],
        "tau_r_nm": a.tau_wheels[:n, 1] - b.tau_wheels[:n, 1],
    }
    out: dict = {"n": int(n), "t_span_s": float(n * (a.t[1] - a.t[0]) if n > 1 else 0.0)}
    for name, d in diffs.items():
        out[f"rms_{name}"] = float(np.sqrt(np.mean(d**2)))
        out[f"max_{name}"] = float(np.abs(d).max())
    beyond = np.zeros(n, dtype=bool)
    for name, bound in DIVERGENCE_BOUNDS.items():
        beyond |= np.abs(diffs[name]) > bound
    first = np.flatnonzero(beyond)
    out["divergence_time_s"] = float(a.t[first[0]]) if len(first) else None
    return out
