"""The figure of `wipmj roa`: one controller's regions of attraction, every plant overlaid, per slice."""

from __future__ import annotations

import re

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from wipmj.output import save_figure  # noqa: E402

# MuJoCo wide and underneath, the analytic models dashed and dotted on top, so no line hides another.
STYLE = {"mujoco": ("C0", "-", 3.5, 1), "full": ("C1", "--", 1.6, 2), "paper": ("C2", ":", 1.8, 3)}


def file_stem(controller: str) -> str:
    """A file name for a controller's figure (a plugin's FILE.py:NAME holds ':' and '/')."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", controller).strip("_")


def plot_each(report: dict, controllers, out) -> dict[str, str]:
    """One figure per controller in out/figures; {controller: its path relative to out}."""
    (out / "figures").mkdir(parents=True, exist_ok=True)
    paths = {c: f"figures/roa_{file_stem(c)}.png" for c in controllers}
    for c, path in paths.items():
        plot_controller(report, c, out / path)
    return paths


def plot_controller(report: dict, controller: str, path) -> None:
    """report: roa.run's, its "slices" {name: [state key, axis label, unit, half-width of the box]}."""
    tilt = report["box"]["tilt_deg"]
    n = len(report["slices"])
    fig, axes = plt.subplots(1, n, figsize=(5.5 * n, 4.9), squeeze=False)
    for ax, (slice_, (_, label, unit, second)) in zip(axes[0], report["slices"].items()):
        ax.plot([-tilt, tilt, tilt, -tilt, -tilt], [-second, -second, second, second, -second],
                color="0.6", lw=0.8, ls="--")  # fmt: skip
        for r in report["regions"]:
            if r["controller"] != controller or r["slice"] != slice_:
                continue
            color, ls, lw, z = STYLE.get(r["plant"], ("k", "-", 1.0, 0))
            if r["error"] or r["empty"]:
                ax.plot([], [], color=color, ls=ls, label=f"{r['plant']}: {'cannot run' if r['error'] else 'empty'}")
                continue
            x, y = np.array(r["boundary"] + r["boundary"][:1]).T
            ax.fill(x, y, color=color, alpha=0.08, zorder=z)
            ax.plot(x, y, color=color, ls=ls, lw=lw, marker=".", ms=4, zorder=z,
                    label=f"{r['plant']} ({100 * r['area_share']:.0f} %)")  # fmt: skip
        ax.set_xlabel("initial tilt alpha0 [deg]")
        ax.set_ylabel(label)
        ax.set_xlim(-1.05 * tilt, 1.05 * tilt)
        ax.set_ylim(-1.05 * second, 1.05 * second)
        ax.axhline(0, color="0.85", lw=0.6, zorder=0)
        ax.axvline(0, color="0.85", lw=0.6, zorder=0)
        ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3, frameon=False)
        ax.set_title(f"(alpha0, {'alpha_dot0' if slice_ == 'rate' else 'v0'}), the rest 0 [{unit}]", fontsize=10)
    fig.suptitle(f"{controller}: the starts it recovers from, inside each plant's line (in brackets: share of the "
                 "search box, dashed)", fontsize=11)  # fmt: skip
    fig.subplots_adjust(left=0.07 * 2 / n, right=0.98, bottom=0.2, top=0.87 if n > 1 else 0.84, wspace=0.25)
    save_figure(fig, path, dpi=110)
    plt.close(fig)
