"""`wipmj identify`: logs in, a fitted MJCF and its report out (docs/identify.md)."""

from __future__ import annotations

import time
from pathlib import Path

import mujoco
import numpy as np

from wipmj.identify import fit, mapping, parameters, recording
from wipmj.output import save_figure, write_json, write_text
from wipmj.robot.model import check_names, load_model

ROBOT_FILE = "robot.xml"


def read_logs(logs: list[str], mapping_path: str | None) -> list[recording.Recording]:
    if mapping_path is None:
        return [recording.from_wipmj_log(p) for p in logs]
    table = mapping.load(mapping_path)
    return [mapping.read(p, table) for p in logs]


def identify(
    logs: list[str],
    names: list[str],
    model_path: str | Path,
    out: Path,
    mapping_path: str | None = None,
    window_s: float = fit.WINDOW_S,
    progress=None,
    compared=fit.COMPARED,
) -> dict:
    """Fit, then write robot.xml (only from a converged fit), report.json, report.md and figures/."""
    say = progress or (lambda _msg: None)
    started = time.perf_counter()
    parameters.check_names(names)
    load_model(model_path)  # a bad model refused in one line before any work
    recs = read_logs(logs, mapping_path)
    spec = parameters.explicit_spec(mujoco.MjSpec.from_file(str(model_path)))
    base = spec.compile()
    params = parameters.parameters(names, base)
    windows = fit.cut_windows(recs, base, window_s, compared)
    say(f"{windows.count} windows of {window_s:g} s from {len(recs)} log(s) at {1 / recs[0].period_s:g} Hz")
    est, residual = fit.fit(parameters.unlimited(spec), params, windows, progress=say)
    wall = time.perf_counter() - started
    report = _report(est, recs, windows, model_path, wall)
    figures = out / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    _sensor_figure(residual, est, figures / "sensors.png")
    _identifiability_figure(est, figures / "identifiability.png")
    robot = out / ROBOT_FILE
    if report["converged"]:
        for p in params.parameters.values():  # the fitted values into the robot's own spec, limits and all
            p.modifier(spec, p)
        fitted = "; ".join(
            f"{r['name']} = {r['fitted']:.6g} +- {r['ci95_half_width']:.2g} {r['unit']}"
            for r in report["parameters"] if r["identifiable"]
        )  # fmt: skip
        xml = f"<!-- wipmj identify from {', '.join(logs)} on {model_path}: {fitted} (95 %) -->\n" + spec.to_xml()
        check_names(mujoco.MjModel.from_xml_string(xml), robot)  # the testbench takes it as --model
        write_text(robot, xml)
        report["robot"] = str(robot)
    elif robot.exists():
        robot.unlink()  # a robot.xml from an earlier run must not pass for this fit's
    write_json(out / "report.json", report)
    write_text(out / "report.md", markdown(report))
    return report


def _report(est: fit.Estimate, recs, windows: fit.Windows, model_path, wall: float) -> dict:
    rows = []
    for i, name in enumerate(est.names):
        p = parameters.PHYSICAL[name]
        rows.append(
            {
                "name": name,
                "unit": p.unit,
                "what": p.what,
                "initial": float(est.initial[i]),
                "fitted": float(est.value[i]),
                "ci95_half_width": float(est.half_width[i]),
                "ci95_half_width_pooled": float(est.half_width_pooled[i]),
                "sensitivity": float(est.sensitivity[i]),
                "identifiable": bool(est.identifiable[i]),
            }
        )
    return {
        "converged": est.converged and bool(est.identifiable.any()),
        "message": est.message,
        "base_model": str(model_path),
        "logs": [recording.describe(r) for r in recs],
        "windows": windows.count,
        "window_s": float(windows.times[0, -1] - windows.times[0, 0] + recs[0].period_s),
        "identifiable_rule": f"95 % half-width <= {fit.IDENTIFIABLE_REL:g} x the fitted value",
        "parameters": rows,
        "rms_before": est.rms_before,
        "rms_after": est.rms_after,
        "residual_evaluations": est.evaluations,
        "wall_s": wall,
    }


def markdown(report: dict) -> str:
    lines = [
        "# wipmj identify",
        "",
        f"Base model `{report['base_model']}`; {len(report['logs'])} log(s): "
        + ", ".join(
            f"`{lg['source']}` ({lg['samples']} samples at {1 / lg['period_s']:g} Hz)" for lg in report["logs"]
        ),
        f"; {report['windows']} windows of {report['window_s']:g} s. Converged: "
        f"{'yes' if report['converged'] else 'NO'} ({report['message']}); {report['wall_s']:.1f} s.",
        "",
        "| parameter | unit | initial | fitted | 95 % interval (windows) | 95 % (pooled, white) | identifiable |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in report["parameters"]:
        ident = "yes" if r["identifiable"] else "**no**: left at its initial value"
        lines.append(
            f"| {r['name']} ({r['what']}) | {r['unit']} | {r['initial']:.5g} | {r['fitted']:.5g} | "
            f"± {r['ci95_half_width']:.3g} | ± {r['ci95_half_width_pooled']:.3g} | {ident} |"
        )
    lines += ["", f"Identifiable: {report['identifiable_rule']} (figures/identifiability.png).", ""]
    lines += ["| sensor | unit | RMS residual before | after |", "|---|---|---|---|"]
    for g, before in report["rms_before"].items():
        unit = recording.GROUPS[g][1]
        lines.append(f"| {g} | {unit} | {before:.4g} | {report['rms_after'][g]:.4g} |")
    lines += ["", "Recorded against replayed sensors, before and after: figures/sensors.png.", ""]
    if report.get("robot"):
        lines.append(f"Fitted robot: `{report['robot']}` (use it as `--model`).")
    else:
        lines.append("No robot.xml written: the fit did not converge.")
    return "\n".join(lines) + "\n"


# what the sensor figure shows: (group, column in the 14-vector, label)
SHOWN = (("gyro", 1, "pitch rate (gyro y) [rad/s]"), ("enc_vel", 9, "left wheel rate [rad/s]"),
         ("accel", 11, "accelerometer x [m/s²]"), ("gyro", 2, "yaw rate (gyro z) [rad/s]"))  # fmt: skip


def _sensor_figure(residual: fit.Residual, est: fit.Estimate, path: Path, seconds: float = 3.0) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    win = residual.win
    shown = [s for s in SHOWN if s[0] in win.groups]
    before, after = residual.predicted(est.x_before), residual.predicted(est.x_after)
    k = max(1, min(win.count, int(np.ceil(seconds / (win.times[0, -1] - win.times[0, 0] + 1e-12)))))
    fig, axes = plt.subplots(len(shown), 1, figsize=(9, 2.1 * len(shown)), sharex=True)
    for ax, (_, col, label) in zip(np.atleast_1d(axes), shown):
        for w in range(k):
            t = win.times[w]
            ax.plot(t, win.measured[w, :, col], color="0.4", lw=0.8, label="recorded" if w == 0 else None)
            ax.plot(t, before[w, :, col], color="tab:red", lw=1.0, ls="--", label="base model" if w == 0 else None)
            ax.plot(t, after[w, :, col], color="tab:blue", lw=1.0, label="fitted" if w == 0 else None)
        ax.set_ylabel(label, fontsize=8)
    axes = np.atleast_1d(axes)
    axes[0].legend(fontsize=8, ncol=3, loc="upper right")
    axes[0].set_title("each window replayed open loop from its start state (windows of the first seconds)", fontsize=9)
    axes[-1].set_xlabel("t [s]")
    fig.subplots_adjust(left=0.1, right=0.98, top=0.93, bottom=0.08, hspace=0.15)
    save_figure(fig, path, 110)
    plt.close(fig)


def _identifiability_figure(est: fit.Estimate, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rel = np.where(np.isfinite(est.half_width), est.half_width / np.maximum(np.abs(est.value), 1e-300), 1e3)
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3))
    colours = ["tab:blue" if ok else "tab:red" for ok in est.identifiable]
    a.bar(est.names, np.maximum(rel, 1e-6), color=colours)
    a.axhline(fit.IDENTIFIABLE_REL, color="k", ls="--", lw=0.8, label=f"identifiable below {fit.IDENTIFIABLE_REL:g}")
    a.set_yscale("log")
    a.set_ylabel("95 % half-width / value")
    a.legend(fontsize=8)
    b.bar(est.names, np.maximum(est.sensitivity, 1e-12), color=colours)
    b.set_yscale("log")
    b.set_ylabel("RMS residual change per 1 % change")
    fig.suptitle("red: not identifiable from this log (left at its initial value)", fontsize=9)
    fig.subplots_adjust(left=0.09, right=0.98, top=0.88, bottom=0.12, wspace=0.35)
    save_figure(fig, path, 110)
    plt.close(fig)
