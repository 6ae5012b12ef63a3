"""Figures of the claims suite: one PNG per claim, the three plants overlaid (wipmj/studies/claims.py)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from wipmj.output import save_figure  # noqa: E402
from wipmj.robot.plants import PLANTS  # noqa: E402
from wipmj.studies import claims  # noqa: E402

COLORS = {"mujoco": "tab:blue", "full": "tab:orange", "paper": "tab:green"}


def _save(fig, path: Path) -> str:
    fig.tight_layout()
    save_figure(fig, path, 80)
    plt.close(fig)
    return path.name


def plot_all(episodes: dict, ctrl_for, out: Path, ids: set[str] | None = None, jobs: int = 1) -> dict[str, str]:
    """Write the figure of every claim whose episodes ran (claims --case runs some) into out, or of
    those among ids (a figure showing several claims is drawn for any of them), the figures shared
    among `jobs` forked workers; returns claim id -> file name."""
    from wipmj.studies import workers

    def wanted(*cids: str) -> bool:
        return ids is None or bool(ids.intersection(cids))

    ran = {key for (key, _), ep in episodes.items() if ep is not None and ep.n > 1}
    series = {}
    for plant in PLANTS:
        ep = episodes.get(("main", plant))
        if ep is not None and ep.n > 1:
            series[plant] = (ep, claims.lyapunov_series(ctrl_for(plant, ()), ep))
    identities = {}
    for plant in PLANTS:
        runs = {n: episodes.get((f"identity/{n}", plant)) for n in claims.TIMESTEP_DIVISORS}
        ident = claims.identity(ctrl_for(plant, ()), runs)
        if ident is not None:
            identities[plant] = ident
    groups = [
        lambda names, cid=cid, k=k: _lyapunov(identities, cid, k, out, names)
        for cid, k in (("theorem1-lyapunov", "2"), ("theorem2-lyapunov", "4"))
        if identities and wanted(cid)
    ]
    if series and wanted("tracking-converges"):
        groups.append(lambda names: _tracking(series, out, names))
    if series and wanted("l2-bound"):
        groups.append(lambda names: _l2(series, ctrl_for, out, names))
    if ran & {"long", "long-noisy"} and wanted("theorem1-bounded", "theorem2-bounded", "theorem3-bounded-signals"):
        groups.append(lambda names: _bounded(episodes, ctrl_for, out, names))
    if any(key.startswith("fraction=") for key in ran) and wanted("remark3-no-prior"):
        groups.append(lambda names: _no_prior(episodes, out, names))
    if any(key.startswith("gain:") for key in ran) and wanted("remark-gains"):
        groups.append(lambda names: _gains(episodes, out, names))

    def drawn(group):  # a group's figures -> {claim id: file name}
        def draw():
            names = {}
            group(names)
            return names

        return draw

    return {k: v for part in workers.forked([drawn(g) for g in groups], jobs) for k, v in part.items()}


def _lyapunov(identities, cid, k, out, names) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for plant, s in identities.items():
        axes[0].plot(s["t"], s[f"V{k}"] - s[f"N{k}"], color=COLORS[plant], label=plant)
        scale = max(float(s[f"D{k}"][-1]), 1e-300)
        axes[1].semilogy(s["t"], np.abs(s[f"R{k}"]) / scale + 1e-12, color=COLORS[plant], lw=0.8, ls=":")
        axes[1].semilogy(s["t"], np.abs(s[f"Rinf{k}"]) / scale + 1e-12, color=COLORS[plant], label=plant)
    axes[1].axhline(claims.IDENTITY_TOL, color="k", ls="--", lw=0.8)
    axes[0].set_title(f"V{k}(t) minus the integral of the terms the theorem neglects", fontsize=9)
    axes[1].set_title(
        "|identity residual| / dissipation: at h -> 0 (solid), at the model's step (dotted), limit (dashed)",
        fontsize=8,
    )
    for ax in axes:
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    names[cid] = _save(fig, out / f"{cid}.png")


def _tracking(series, out, names) -> None:
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    for plant, (_, s) in series.items():
        for i, ax in enumerate(axes.ravel()):
            ax.plot(s["t"], s["z"][i], color=COLORS[plant], lw=0.9, label=plant)
    for i, ax in enumerate(axes.ravel()):
        ax.set_ylabel(f"z{i + 1} [{'rad' if i % 2 == 0 else 'rad/s'}]")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    names["tracking-converges"] = _save(fig, out / "tracking-converges.png")


def _l2(series, ctrl_for, out, names) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for plant, (ep, s) in series.items():
        cfg = ctrl_for(plant, ()).config
        dt = float(ep.t[1] - ep.t[0])
        for ax, (ca, cb), (ia, ib), v in (
            (axes[0], (cfg.c1, cfg.c2), (0, 1), "V2"),
            (axes[1], (cfg.c3, cfg.c4), (2, 3), "V4"),
        ):
            ax.plot(
                s["t"], np.cumsum(ca * s["z"][ia] ** 2 + cb * s["z"][ib] ** 2) * dt, color=COLORS[plant], label=plant
            )
            ax.axhline(s[v][0], color=COLORS[plant], ls="--", lw=0.8)
    axes[0].set_title("heading: integral of c1 z1^2 + c2 z2^2 (dashed: V2(0))", fontsize=9)
    axes[1].set_title("tilt: integral of c3 z3^2 + c4 z4^2 (dashed: V4(0))", fontsize=9)
    for ax in axes:
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="lower right")
    names["l2-bound"] = _save(fig, out / "l2-bound.png")


def _bounded(episodes, ctrl_for, out, names) -> None:
    for cid, part in (("theorem1-bounded", "heading"), ("theorem2-bounded", "tilt")):
        fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
        for ax, key in zip(axes, ("long", "long-noisy")):
            for plant in PLANTS:
                ep = episodes.get((key, plant))
                if ep is None or ep.n < 2:
                    continue
                ctrl = ctrl_for(plant, ())
                sl = slice(0, ctrl.n_heading) if part == "heading" else slice(ctrl.n_heading, None)
                ax.plot(ep.t, ep.estimates[:, sl] / ctrl.true_state[sl], color=COLORS[plant], lw=0.8)
            ax.set_title(f"{part} estimates / true value, {'paper' if key == 'long' else 'noisy-sensors'}", fontsize=9)
            ax.set_xlabel("time [s]")
            ax.grid(alpha=0.3)
        axes[0].plot([], [], color="k", label="one line per estimate; colour = plant")
        axes[0].legend(fontsize=8)
        names[cid] = _save(fig, out / f"{cid}.png")

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for plant in PLANTS:
        ep = episodes.get(("long", plant))
        if ep is not None and ep.n > 1:
            axes[0].plot(ep.t, ep.truth[:, 1], color=COLORS[plant], label=plant)
            axes[1].plot(ep.t, ep.truth[:, 4], color=COLORS[plant], label=plant)
    axes[0].set_ylabel("distance s [m]")
    axes[1].set_ylabel("speed v [m/s]")
    for ax in axes:
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    names["theorem3-bounded-signals"] = _save(fig, out / "theorem3-bounded-signals.png")


def _no_prior(episodes, out, names) -> None:
    fig, axes = plt.subplots(1, len(PLANTS), figsize=(13, 3.8), sharey=True)
    for ax, plant in zip(axes, PLANTS):
        for f, ls in zip(claims.FRACTIONS, ("-", "--", ":")):
            ep = episodes.get((f"fraction={f:g}", plant))
            if ep is not None and ep.n > 1:
                ax.plot(ep.t, np.degrees(ep.truth[:, 2]), ls, color=COLORS[plant], label=f"estimates start at {f:g} x")
        ax.set_title(plant, fontsize=9)
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[0].set_ylabel("tilt alpha [deg]")
    names["remark3-no-prior"] = _save(fig, out / "remark3-no-prior.png")


def _gains(episodes, out, names) -> None:
    fig, axes = plt.subplots(2, 3, figsize=(13, 7))
    for row, (subsystem, gain_axes) in enumerate(claims.GAIN_AXES.items()):
        for (key, grid), ls in zip(gain_axes.items(), ("-", "--")):
            middle = grid[len(grid) // 2]
            for plant in PLANTS:
                eps = [episodes.get((f"gain:{key}={v:g}", plant)) for v in grid]
                if any(ep is None or ep.n < 2 for ep in eps):
                    continue
                measured = [claims.gain_measures(ep, subsystem) for ep in eps]
                for ax, m in zip(axes[row], ("tracking", "velocity", "effort")):
                    label = f"{key} ({plant})" if m == "tracking" else None
                    ax.plot([v / middle for v in grid], [x[m] for x in measured], ls, marker="o", ms=3,
                            color=COLORS[plant], label=label)  # fmt: skip
        for ax, title in zip(axes[row], ("integral of squared error", "peak rate", "integral of tau^2")):
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_title(f"{subsystem}: {title}", fontsize=9)
            ax.set_xlabel("gain / its default")
            ax.grid(alpha=0.3, which="both")
        axes[row, 0].legend(fontsize=6)
    names["remark-gains"] = _save(fig, out / "remark-gains.png")
