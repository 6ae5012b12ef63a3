"""The summary figures and the model-vs-physics gap on made-up episodes whose answers are known
by construction (independent of any simulation): definitions of docs/validation.md."""

import math

import numpy as np
import pytest

from wipmj.loop import metrics
from wipmj.loop.episode import Episode
from wipmj.studies import compare

DT = 0.01


def episode(n=1000, status="ok", error="", k_state=2, **columns) -> Episode:
    """An episode of n samples at DT: at rest and on target unless columns say otherwise."""
    z = np.zeros
    arrays = {
        "truth": z((n, 6)), "estimate": z((n, 6)), "reference": z((n, 6)), "tau_generalized": z((n, 2)),
        "tau_wheels": z((n, 2)), "saturated": z((n, 2), dtype=bool), "estimates": z((n, k_state)),
        "lyapunov": z(n), "sensors": z((n, 14)), "normal_forces": z((n, 2)), "qpos": z((n, 9)), "qvel": z((n, 8)),
    }  # fmt: skip
    arrays.update(columns)
    return Episode(
        t=np.arange(n) * DT, **arrays, estimate_names=tuple(f"x{i}" for i in range(k_state)), status=status,
        t_end_s=n * DT, plant="mujoco", controller="c", scenario="s", error=error,
    )  # fmt: skip


def running(ep: Episode, splits=(0, 137, 500, 501)) -> dict:
    """The runner's block-by-block summary of the same episode, fed in uneven blocks."""
    r = metrics.Running(DT)
    edges = sorted({*(s for s in splits if s < ep.n), ep.n})
    for a, b in zip(edges[:-1], edges[1:]):
        r.update(
            {
                k: getattr(ep, k)[a:b]
                for k in ("truth", "estimate", "reference", "tau_wheels", "saturated", "estimates")
            },
            a,
        )
    return r.result(ep)


def both(ep):
    return metrics.summarize_arrays(ep), running(ep)


def test_convergence_time_is_the_first_instant_after_which_both_tolerances_hold():
    truth = np.zeros((1000, 6))
    truth[:450, 2] = math.radians(2.0)  # tilted until 4.5 s
    truth[:100, 0] = 0.5  # off heading until 1 s
    for m in both(episode(truth=truth)):
        assert m["t_converge_s"] == pytest.approx(4.5) and m["converged"]  # by 5 s
    truth[:550, 2] = math.radians(2.0)  # until 5.5 s: too late
    for m in both(episode(truth=truth)):
        assert m["t_converge_s"] == pytest.approx(5.5) and not m["converged"]
    truth[:, 2] = 0.0
    truth[:, 0] = 0.02  # heading 0.02 rad off throughout: the 0.01 rad tolerance never holds
    for m in both(episode(truth=truth)):
        assert m["t_converge_s"] is None and not m["converged"]


def test_the_boundaries_the_definitions_name():
    # "|alpha| < 0.5 deg": exactly 0.5 deg is outside; "converged by 5 s": at exactly 5 s it is.
    truth = np.zeros((1000, 6))
    truth[:, 2] = np.radians(0.5)
    for m in both(episode(truth=truth)):
        assert m["t_converge_s"] is None
    truth = np.zeros((1000, 6))
    truth[:500, 2] = np.radians(1.0)
    for m in both(episode(truth=truth)):
        assert m["t_converge_s"] == 5.0 and m["converged"]
    truth = np.zeros((1000, 6))
    truth[:, 0] = 0.01  # "|theta - theta_d| < 0.01 rad": exactly 0.01 rad is outside
    for m in both(episode(truth=truth)):
        assert m["t_converge_s"] is None


def test_no_turn_radius_without_turning():
    for omega, v in ((0.0, 0.0), (1e-7, 0.5), (-1e-7, 0.5)):  # below 1e-6 rad/s: going straight
        truth = np.zeros((10, 6))
        truth[-1, 3], truth[-1, 4] = omega, v
        for m in both(episode(10, truth=truth)):
            assert m["turn_radius_m"] == math.inf


def test_only_the_first_sample_outside_converges_one_step_later():
    truth = np.zeros((1000, 6))
    truth[0, 2] = math.radians(1.0)
    for m in both(episode(truth=truth)):
        assert m["t_converge_s"] == pytest.approx(DT)
    for m in both(episode()):
        assert m["t_converge_s"] == 0.0


def test_inside_at_the_start_but_not_at_the_end_never_converged():
    truth = np.zeros((1000, 6))
    truth[-1, 2] = math.radians(1.0)
    for m in both(episode(truth=truth)):
        assert m["t_converge_s"] is None


def test_a_fall_has_no_convergence_and_is_marked_fell_a_divergence_is_not():
    fell, diverged = episode(status="fell"), episode(status="diverged", error="boom")
    for m in both(fell):
        assert m["t_converge_s"] is None and m["fell"] and m["status"] == "fell"
    for m in both(diverged):
        assert not m["fell"] and m["error"] == "boom"
    assert metrics.summarize_arrays(episode())["error"] is None
    for status in ("ok", "interrupted", "error"):
        assert not any(m["fell"] for m in both(episode(status=status)))


def test_rms_after_10_s_peak_torque_saturation_and_final_values():
    n = 2000  # 20 s
    truth = np.zeros((n, 6))
    truth[1000:, 2] = math.radians(0.3)  # 0.3 deg from t = 10 s on
    truth[1000::2, 0] = 0.004  # heading error 0.004 rad on every other sample after 10 s
    truth[-1, 1], truth[-1, 3], truth[-1, 4] = 7.5, 0.25, 0.5  # s, omega, v at the end
    tau = np.zeros((n, 2))
    tau[300, 1] = -0.8  # the peak: |-0.8| N m (below 1 N m)
    tau[:, 0] = 0.1
    sat = np.zeros((n, 2), dtype=bool)
    sat[10:20, 0] = True
    sat[15:25, 1] = True  # 15 steps with a wheel saturated
    est = np.zeros((n, 6))
    est[:, 1] = 0.02  # the estimator is 2 cm off in s
    estimates = np.tile([1.5, -2.0], (n, 1))
    ep = episode(n, truth=truth, tau_wheels=tau, saturated=sat, estimate=est + truth, estimates=estimates)
    for m in both(ep):
        assert m["rms_tilt_deg_after_10s"] == pytest.approx(0.3)
        assert m["rms_heading_err_rad_after_10s"] == pytest.approx(0.004 / math.sqrt(2))
        assert m["peak_wheel_torque_nm"] == pytest.approx(0.8)
        assert m["rms_wheel_torque_nm"] == pytest.approx(math.sqrt((n * 0.01 + 0.64) / (2 * n)))
        assert m["saturation_fraction"] == pytest.approx(15 / n)
        assert m["estimator_rms_err"]["s"] == pytest.approx(0.02) and m["estimator_rms_err"]["alpha"] == 0.0
        assert m["final_estimates"] == {"x0": 1.5, "x1": -2.0}
        assert (m["final_distance_m"], m["final_speed_m_s"]) == (7.5, 0.5)
        assert m["turn_radius_m"] == pytest.approx(0.5 / 0.25)  # a circle: v / omega
        assert m["max_abs_tilt_deg"] == pytest.approx(0.3)


def test_an_episode_without_samples():
    for m in both(episode(0)):
        assert m["t_converge_s"] is None and math.isnan(m["max_abs_tilt_deg"]) and m["peak_wheel_torque_nm"] == 0.0
        assert m["saturation_fraction"] == 0.0 and m["final_estimates"] == {} and math.isnan(m["final_speed_m_s"])


def test_the_printed_summary_says_what_the_figures_say():
    m = metrics.summarize_arrays(episode(status="fell", error="boom"))
    m["saturation_fraction"] = 0.125
    text = metrics.format_summary(m)
    first = text.splitlines()[0]
    assert first == "s on mujoco with c: fell at t = 10.00 s (boom)"
    assert "saturated 12.5 % of steps" in text and "final estimates: x0 0, x1 0" in text
    assert "estimator RMS error: theta 0.00e+00," in text
    ok = metrics.format_summary(metrics.summarize_arrays(episode()))
    assert ok.splitlines()[0] == "s on mujoco with c: ok" and "by 5 s): yes, from t = 0.00 s" in ok
    assert "by 5 s): no" in text


def test_gap_of_two_made_up_episodes():
    n = 500
    a_truth, b_truth = np.zeros((n, 6)), np.zeros((n, 6))
    a_truth[:, 1], b_truth[:, 1] = 0.4, 0.1  # s: 0.3 m apart everywhere
    b_truth[200:, 4] = 0.15  # v: 0.15 m/s apart from t = 2 s (beyond the 0.1 m/s bound)
    b_truth[:, 0] = 0.004  # theta: 0.004 rad apart (within its 0.01 rad bound)
    a_tau = np.zeros((n, 2))
    a_tau[:, 1] = 2.0
    g = compare.gap(episode(n, truth=a_truth, tau_wheels=a_tau), episode(n + 100, truth=b_truth))
    assert g["n"] == n and g["t_span_s"] == pytest.approx(n * DT)
    assert g["rms_s_m"] == pytest.approx(0.3) and g["max_s_m"] == pytest.approx(0.3)
    assert g["rms_theta_rad"] == pytest.approx(0.004)
    assert g["rms_v_m_s"] == pytest.approx(0.15 * math.sqrt(300 / n)) and g["max_v_m_s"] == pytest.approx(0.15)
    assert g["rms_tau_r_nm"] == pytest.approx(2.0) and g["rms_tau_l_nm"] == 0.0 and g["rms_alpha_deg"] == 0.0
    assert g["divergence_time_s"] == pytest.approx(2.0)
    assert compare.gap(episode(n), episode(n))["divergence_time_s"] is None
    assert compare.gap(episode(0), episode(n)) == {"n": 0, "t_span_s": 0.0, "divergence_time_s": 0.0}
    assert compare.gap(episode(1), episode(n))["t_span_s"] == 0.0  # one common sample spans no time
    assert compare.gap(episode(2), episode(n))["t_span_s"] == pytest.approx(2 * DT)
    heading = np.zeros((n, 6))
    heading[100:, 0] = 0.02  # 0.02 rad apart from 1 s: beyond the 0.01 rad bound
    assert compare.gap(episode(n, truth=heading), episode(n))["divergence_time_s"] == pytest.approx(1.0)
    tilt = np.zeros((n, 6))
    tilt[50:, 2] = math.radians(0.6)  # 0.6 deg apart from 0.5 s: beyond the 0.5 deg bound
    assert compare.gap(episode(n, truth=tilt), episode(n))["divergence_time_s"] == pytest.approx(0.5)
    tilt[:, 2] = np.radians(0.5)  # exactly the 0.5 deg bound: not more than it, so no divergence
    assert compare.gap(episode(n, truth=tilt), episode(n))["divergence_time_s"] is None
