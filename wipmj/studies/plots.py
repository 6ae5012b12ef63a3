"""Figures in the layout of the paper's Fig. 2 (tilt, tilt rate, velocity, displacement) and Fig. 3
(control inputs, parameter estimates), plus heading tracking; several episodes can be overlaid."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from wipmj.loop.episode import Episode  # noqa: E402
from wipmj.output import save_figure  # noqa: E402

PLANT_COLORS = {"mujoco": "tab:blue", "full": "tab:orange", "paper": "tab:green"}
# Overlaid episodes often coincide (MuJoCo and the full model agree to ~0.002 deg): each later one is
# thinner, dashed and drawn above the one before, so a wider line still shows at the edges and in the gaps.
OVERLAY = (
    {"lw": 3.4, "ls": "-", "alpha": 0.6, "zorder": 2.0},
    {"lw": 1.6, "ls": "--", "zorder": 2.1},
    {"lw": 1.3, "ls": ":", "zorder": 2.2},
    {"lw": 1.0, "ls": "-.", "zorder": 2.3},
)
SINGLE = {"lw": 1.2, "ls": "-", "zorder": 2.0}
RIGHT_WHEEL = {"marker": "x", "ms": 4}  # marks the right wheel's (or tau1's) line: dashes already tell plants apart
SPREAD_RAW = 10.0  # states without a true value share a raw axis when their peaks are within this factor
# A figure's panel is ~500 px wide: more points than this per line add drawing time, not detail.
# Each line keeps every bin's minimum and maximum (envelope()), so spikes and noise bands show as drawn.
FIGURE_POINTS = 1500
PLOTTED = ("truth", "estimate", "reference", "tau_generalized", "tau_wheels", "estimates")


def envelope(ep: Episode, points: int = FIGURE_POINTS) -> Episode:
    """The episode with its plotted arrays (PLOTTED) cut to about `points` rows: each of points/2 bins
    becomes its minimum and its maximum, column by column, in the order they occurred (at the bin's
    first and middle time), and the last row stays the last row. A short enough episode is returned as is."""
    bins = points // 2
    k = ep.n // bins if bins else 0
    if k < 2:
        return ep
    used = bins * k

    def cut(a: np.ndarray) -> np.ndarray:
        shaped = a[:used].reshape(bins, k, -1)
        lo, hi = shaped.min(axis=1), shaped.max(axis=1)
        rising = shaped.argmin(axis=1) <= shaped.argmax(axis=1)
        pair = np.stack([np.where(rising, lo, hi), np.where(rising, hi, lo)], axis=1)
        return np.concatenate([pair.reshape(2 * bins, *a.shape[1:]), a[-1:]])

    t = np.concatenate([np.column_stack([ep.t[:used:k], ep.t[k // 2 : used : k]]).ravel(), ep.t[-1:]])
    return dataclasses.replace(ep, t=t, **{name: cut(getattr(ep, name)) for name in PLOTTED})


def plot_episodes(episodes: list[Episode], labels: list[str], path: str | Path, title: str = "", **options) -> None:
    """Write episode_figure(episodes, labels, title, **options) as a PNG, each episode cut to its
    envelope() (the same picture, a fraction of the points to draw)."""
    fig = episode_figure([envelope(ep) for ep in episodes], labels, title, **options)
    save_figure(fig, path, 90)
    plt.close(fig)


def _styles(labels: list[str]) -> list[dict]:
    if len(labels) == 1:
        return [{**SINGLE, "color": PLANT_COLORS.get(labels[0], "C0")}]
    return [{**OVERLAY[i % len(OVERLAY)], "color": PLANT_COLORS.get(label, f"C{i}")} for i, label in enumerate(labels)]


def _marks(ep: Episode) -> dict:
    return {**RIGHT_WHEEL, "markevery": max(1, ep.n // 25)}


def _known(value) -> bool:
    return value is not None and math.isfinite(value) and value != 0.0


def episode_figure(
    episodes: list[Episode],
    labels: list[str],
    title: str = "",
    tau_max: float | None = None,
    true_values: dict[str, float | None] | None = None,
):
    """The figure: Fig. 2 panels, wheel torques (with +-tau_max when given), the controller's state
    (each estimate over its true value where true_values knows it, else raw: _raw), heading; one line per
    episode. A controller without state gets its commanded generalized torques instead: no empty panel."""
    styles = _styles(labels)
    truth = true_values or {}
    names = list(dict.fromkeys(n for ep in episodes for n in ep.estimate_names))
    known = [n for n in names if _known(truth.get(n))]
    unknown = [n for n in names if n not in known]
    state_panels = [p for p, ns in (("ratio", known), ("raw", unknown)) if ns] or ["generalized"]
    kinds = ["tilt", "rate", "v", "s", "tau", state_panels[0], "heading", "heading_err", *state_panels[1:]]
    rows = math.ceil(len(kinds) / 2)
    # Fixed margins in inches instead of tight_layout (half a figure's drawing time): the widest y
    # labels are two lines of ~40 characters at the default size.
    height = 2.75 * rows
    fig, grid = plt.subplots(rows, 2, figsize=(12, height), sharex=True, squeeze=False)
    fig.subplots_adjust(left=0.8 / 12, right=1 - 0.25 / 12, wspace=0.28, top=1 - 0.45 / height, bottom=0.45 / height,
                        hspace=0.12)  # fmt: skip
    cells = list(grid.flat)
    for ax in cells[len(kinds) :]:  # no empty panel: the cell above shows the time axis instead
        fig.delaxes(ax)
        cells[cells.index(ax) - 2].xaxis.set_tick_params(labelbottom=True)
    ax = dict(zip(kinds, cells))
    for ep, label, style in zip(episodes, labels, styles):
        t = ep.t
        ax["tilt"].plot(t, np.degrees(ep.truth[:, 2]), label=label, **style)
        if len(episodes) == 1:
            ax["tilt"].plot(t, np.degrees(ep.estimate[:, 2]), ":", color="k", lw=0.8, label="estimate", zorder=3)
            ax["tilt"].plot(t, np.degrees(ep.reference[:, 3]), "--", color="grey", lw=0.8, label="reference", zorder=3)
        ax["rate"].plot(t, np.degrees(ep.truth[:, 5]), **style)
        ax["v"].plot(t, ep.truth[:, 4], **style)
        ax["s"].plot(t, ep.truth[:, 1], **style)
        ax["tau"].plot(t, ep.tau_wheels[:, 0], **style)
        ax["tau"].plot(t, ep.tau_wheels[:, 1], **style, **_marks(ep))
        ax["heading"].plot(t, ep.truth[:, 0], **style)
        ax["heading_err"].plot(t, ep.truth[:, 0] - ep.reference[:, 0], **style)
    if tau_max is not None:
        for sign in (1, -1):
            ax["tau"].axhline(sign * tau_max, color="k", ls="--", lw=0.9, zorder=1,
                              label=f"±τmax = {tau_max:g} N m (wheel limit)" if sign > 0 else None)  # fmt: skip
        ax["tau"].legend(fontsize=7, loc="upper right")
    if "ratio" in ax:
        _ratios(ax["ratio"], episodes, styles, labels, known, truth)
    if "raw" in ax:
        _raw(ax["raw"], episodes, styles, labels, unknown)
    if "generalized" in ax:
        _generalized(ax["generalized"], episodes, styles)
    if episodes:
        ax["heading"].plot(episodes[0].t, episodes[0].reference[:, 0], "--", color="grey", lw=0.8, label="theta_d",
                           zorder=3)  # fmt: skip
        ax["heading"].legend(loc="upper left", fontsize=8)
        ax["tilt"].legend(fontsize=8, title=_overlay_note(labels), title_fontsize=7)
    ylabels = {
        "tilt": "tilt alpha [deg]",
        "rate": "tilt rate [deg/s]",
        "v": "forward velocity v [m/s]",
        "s": "displacement s [m]",
        "tau": "wheel torque [N m]\n(plain: left, x: right)",
        "heading": "heading theta [rad]",
        "heading_err": "heading error [rad]",
    }
    for kind, a in ax.items():
        if kind in ylabels:
            a.set_ylabel(ylabels[kind])
        a.grid(alpha=0.3)
    for kind in kinds[-2:]:
        ax[kind].set_xlabel("time [s]")
    fig.suptitle(title or "Fig. 2 (tilt, rate, velocity, displacement) and Fig. 3 (inputs, estimates) layout")
    return fig


def _overlay_note(labels: list[str]) -> str | None:
    if len(labels) < 2:
        return None
    return "wide line under dashed ones:\nwhere they coincide both show"


def _columns(ep: Episode, name: str):
    return ep.estimates[:, ep.estimate_names.index(name)] if name in ep.estimate_names else None


def _state_legend(a, episodes, styles, labels, names, extra=(), title=None) -> None:
    """Colour: the state; line style: the episode (plant), as in the other panels."""
    handles = [Line2D([], [], color=f"C{j}", lw=1.5, label=n) for j, n in enumerate(names)]
    if len(episodes) > 1:
        handles += [Line2D([], [], **{**s, "color": "k", "alpha": 0.7}, label=lab) for s, lab in zip(styles, labels)]
    a.legend(handles=[*handles, *extra], fontsize=6.5, ncol=3 if len(handles) > 8 else 2, loc="best",
             title=title, title_fontsize=6.5)  # fmt: skip


def _state_style(style: dict, j: int, single: bool) -> dict:
    return {**style, "color": f"C{j}", **({"lw": 1.0} if single else {})}


def _ratios(a, episodes, styles, labels, names, truth) -> None:
    """Each state over its true value: the backstepping estimates span ~0.1 ... 255 raw, ~0.5 ... 2 so."""
    for ep, style in zip(episodes, styles):
        for j, n in enumerate(names):
            x = _columns(ep, n)
            if x is not None:
                a.plot(ep.t, x / truth[n], **_state_style(style, j, len(episodes) == 1))
    true_line = a.axhline(1.0, color="grey", ls="-", lw=2.0, alpha=0.4, zorder=1, label="true value")
    # Ratios that coincide (several backstepping estimates stay at their initial 0.5) hide each other:
    # the legend gives where each ends.
    first = episodes[0] if episodes else None
    ends = [x[-1] / truth[n] if first and (x := _columns(first, n)) is not None and len(x) else math.nan for n in names]
    shown = [f"{n}: {end:.2f}" for n, end in zip(names, ends)]
    where = f" on {labels[0]}" if len(episodes) > 1 else ""
    _state_legend(a, episodes, styles, labels, shown, [true_line], title=f"state: its ratio at the end{where}")
    a.set_ylabel("controller state / its true value\n(1: the true value)")


def _raw(a, episodes, styles, labels, names) -> None:
    """States without a true value: raw, on their own axis; each over its peak |value| (shown in the
    legend) when their scales differ by more than SPREAD_RAW, so a small one is not a flat line at 0."""
    peaks = {}
    for n in names:
        cols = [np.abs(x) for ep in episodes if (x := _columns(ep, n)) is not None and len(x)]
        finite = [float(np.nanmax(c)) for c in cols if np.isfinite(c).any()]
        peaks[n] = max(finite, default=0.0)
    nonzero = [p for p in peaks.values() if p > 0]
    scaled = bool(nonzero) and max(nonzero) > SPREAD_RAW * min(nonzero)
    for ep, style in zip(episodes, styles):
        for j, n in enumerate(names):
            x = _columns(ep, n)
            if x is not None:
                scale = peaks[n] if scaled and peaks[n] > 0 else 1.0
                a.plot(ep.t, x / scale, **_state_style(style, j, len(episodes) == 1))
    shown = [f"{n} (peak {peaks[n]:.3g})" for n in names] if scaled else names
    _state_legend(a, episodes, styles, labels, shown)
    a.set_ylabel(
        "controller state / its peak |value|\n(no true value known)"
        if scaled
        else "controller state, raw\n(no true value known)"
    )


def _generalized(a, episodes, styles) -> None:
    """The commanded generalized torques (the controller has no state to show): tau2 on the left axis,
    tau1 (marked x) on its own right axis, as their scales differ."""
    right = a.twinx()
    for ep, style in zip(episodes, styles):
        a.plot(ep.t, ep.tau_generalized[:, 1], **style)
        right.plot(ep.t, ep.tau_generalized[:, 0], **style, **_marks(ep))
    a.set_ylabel("commanded forward tau2 [N]\n(plain, left axis)")
    right.set_ylabel("commanded yaw tau1 [N m]\n(x, right axis)")


def plot_gaps(report: dict, path: str | Path) -> None:
    """Summary figure: RMS tilt and speed gaps (MuJoCo minus each analytic plant) per case, log scale."""
    cases = [c for c in report["cases"] if c.get("gaps")]
    names = [c["name"] for c in cases]
    x = np.arange(len(cases))
    # Fixed margins instead of tight_layout (most of the figure's time): the case names, rotated, take
    # up to ~0.05 in a character below the axes (8 pt at 60 degrees).
    width, below = max(8, 0.8 * len(cases) + 4), 0.4 + 0.05 * max(map(len, names), default=0)
    fig, axes = plt.subplots(1, 2, figsize=(width, 3.2 + below))
    fig.subplots_adjust(left=0.7 / width, right=1 - 0.2 / width, wspace=0.15, bottom=below / (3.2 + below),
                        top=1 - 0.45 / (3.2 + below))  # fmt: skip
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
    save_figure(fig, path, 90)
    plt.close(fig)
