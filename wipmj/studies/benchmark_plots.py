"""The summary figure of `wipmj benchmark`: robustness and the largest recoverable tilt per controller
and plant, side by side."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from wipmj.output import save_figure  # noqa: E402
from wipmj.studies.roa_plots import STYLE  # noqa: E402  (each plant's colour, as in the ROA figures)


def plot_benchmark(report: dict, path) -> None:
    controllers, plants = report["controllers"], report["plants"]
    rows = {(r["controller"], r["plant"]): r for r in report["rows"]}
    fig, (a_rob, a_tilt) = plt.subplots(1, 2, figsize=(12, 4.8))
    x = np.arange(len(controllers))
    width = 0.8 / len(plants)
    for j, plant in enumerate(plants):
        share, lo, hi, tilt = [], [], [], []
        for c in controllers:
            r = rows[(c, plant)]
            ok = not r["error"]
            share.append(100 * r["robust_share"] if ok else np.nan)
            lo.append(100 * (r["robust_share"] - r["robust_ci"][0]) if ok else 0)
            hi.append(100 * (r["robust_ci"][1] - r["robust_share"]) if ok else 0)
            tilt.append(r["roa_largest_tilt_deg"] if ok and r["roa_largest_tilt_deg"] is not None else np.nan)
        pos = x - 0.4 + width * (j + 0.5)
        color = STYLE[plant][0] if plant in STYLE else f"C{j}"
        a_rob.bar(pos, share, width, yerr=[lo, hi], capsize=2, color=color, label=plant)
        a_tilt.bar(pos, tilt, width, color=color, label=plant)
    rb = report["robustness"]
    a_rob.set_ylabel("recovered [%] (95 % Wilson interval)")
    a_rob.set_title(f"robustness: mass, CoM +-{100 * rb['parameter_error']:.0f} %, pushes to {rb['push_n']:g} N "
                    f"({report['episodes']} draws)", fontsize=10)  # fmt: skip
    a_rob.set_ylim(0, 105)
    a_tilt.set_ylabel("largest tilt recovered from rest [deg]")
    a_tilt.set_title("region of attraction along the tilt axis", fontsize=10)
    for ax in (a_rob, a_tilt):
        ax.set_xticks(x, controllers, rotation=25, ha="right", fontsize=8)
        ax.grid(axis="y", color="0.9")
        ax.set_axisbelow(True)
    fig.legend(*a_tilt.get_legend_handles_labels(), loc="upper center", ncol=len(plants), fontsize=9, frameon=False)
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.22, top=0.86, wspace=0.2)
    save_figure(fig, path, dpi=110)
    plt.close(fig)
