"""Figures in the layout of the paper's Fig. 2 (tilt, tilt rate, velocity, displacement) and Fig. 3
(control inputs, parameter estimates), plus heading tracking; several episodes can be overlaid."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from wipmj.loop.episode import Episode  # noqa: E402
from wipmj.output import save_figure  # noqa: E402


def plot_episodes(episodes: list[Episode], labels: list[str], path: str | Path, title: str = "") -> None:
    """Write a 4x2 PNG: Fig. 2 panels, Fig. 3 panels and heading, one line per episode."""
    fig, axes = plt.subplots(4, 2, figsize=(12, 11), sharex=True)
    (a_tilt, a_rate), (a_v, a_s), (a_tau, a_est), (a_head, a_herr) = axes
    for ep, label in zip(episodes, labels):
        t = ep.t
        line = a_tilt.plot(t, np.degrees(ep.truth[:, 2]), label=label)[0]
        color = line.get_color()
        if len(episodes) == 1:
            a_tilt.plot(t, np.degrees(ep.estimate[:, 2]), ":", color="k", lw=0.8, label="estimate")
            a_tilt.plot(t, np.degrees(ep.reference[:, 3]), "--", color="grey", lw=0.8, label="reference")
        a_rate.plot(t, np.degrees(ep.truth[:, 5]), color=color)
        a_v.plot(t, ep.truth[:, 4], color=color)
        a_s.plot(t, ep.truth[:, 1], color=color)
        a_tau.plot(t, ep.tau_wheels[:, 0], color=color, lw=1.0)
        a_tau.plot(t, ep.tau_wheels[:, 1], "--", color=color, lw=1.0)
        if ep.estimates.shape[1]:
            x0 = ep.estimates[0]
            safe = np.where(np.abs(x0) > 1e-12, x0, 1.0)
            if len(episodes) == 1:
                for i, name in enumerate(ep.estimate_names):
                    a_est.plot(t, ep.estimates[:, i] / safe[i], lw=0.9, label=name)
                a_est.legend(fontsize=7, ncol=2)
            else:
                a_est.plot(t, ep.estimates / safe, color=color, lw=0.8)
        a_head.plot(t, ep.truth[:, 0], color=color)
        a_herr.plot(t, ep.truth[:, 0] - ep.reference[:, 0], color=color)
    if episodes:
        a_head.plot(episodes[0].t, episodes[0].reference[:, 0], "--", color="grey", lw=0.8, label="theta_d")
        a_head.legend(loc="upper left", fontsize=8)
    a_tilt.legend(fontsize=8)
    for ax, ylabel in [
        (a_tilt, "tilt alpha [deg]"),
        (a_rate, "tilt rate [deg/s]"),
        (a_v, "forward velocity v [m/s]"),
        (a_s, "displacement s [m]"),
        (a_tau, "wheel torque [N m]\n(solid left, dashed right)"),
        (a_est, "estimates / initial value"),
        (a_head, "heading theta [rad]"),
        (a_herr, "heading error [rad]"),
    ]:
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(title or "Fig. 2 (tilt, rate, velocity, displacement) and Fig. 3 (inputs, estimates) layout")
    fig.tight_layout()
    save_figure(fig, path, 90)
    plt.close(fig)


def plot_gaps(report: dict, path: str | Path) -> None:
    """Summary figure: RMS tilt and speed gaps (MuJoCo minus each analytic plant) per case, log scale."""
    cases = [c for c in report["cases"] if c.get("gaps")]
    names = [c["name"] for c in cases]
    x = np.arange(len(cases))
    fig, axes = plt.subplots(1, 2, figsize=(max(8, 0.8 * len(cases) + 4), 4.5))
    for ax, key, unit, limit in [
        (axes[0], "rms_alpha_deg", "RMS tilt gap [deg]", report["criteria"]["full_gap_limits"]["rms_alpha_deg"]),
        (axes[1], "rms_v_m_s", "RMS speed gap [m/s]", report["criteria"]["full_gap_limits"]["rms_v_m_s"]),
    ]:
        for offset, variant, color in [(-0.2, "full", "tab:blue"), (0.2, "paper", "tab:red")]:
            values = [max(c["gaps"][variant].get(key) or 0.0, 1e-7) for c in cases]
            ax.bar(x + offset, values, width=0.4, color=color, label=f"{variant} model")
        ax.axhline(limit, color="k", ls="--", lw=0.8, label="limit for the full model")
        ax.set_yscale("log")
        ax.set_xticks(x, names, rotation=60, ha="right", fontsize=8)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3, axis="y")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"analytic model vs contact physics, suite '{report['suite']}'")
    fig.tight_layout()
    save_figure(fig, path, 90)
    plt.close(fig)
