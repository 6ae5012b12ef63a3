"""``wipmj validate --suite claims``: the paper's claims about its own law, checked one by one on each plant.

Each claim has an id, the paper's equation or theorem, what is measured, and holds / fails
(None with the reason when it cannot be evaluated).  docs/claims.md gives the reasoning for
every criterion.  The controller is ``backstepping`` (the paper's law, docs/controller.md) unless
another with the same structure is given (check_controller: the paper's adaptive states, errors()
and lyapunov_parts(), e.g. a subclass of the built-in).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

from wipmj.loop import metrics
from wipmj.progress import bar
from wipmj.robot.plants import PLANTS
from wipmj.studies import workers

CONTROLLER = "backstepping"
# Boundedness from a finite run: an estimate still settling and one drifting look alike until the
# slowest estimate has settled (theta2's friction term on MuJoCo: 2.3 %/min over 300-600 s, 0.14 %/min
# over 600-1200 s), so the long runs last 20 minutes and the drift is fitted over their last quarter.
LONG_S = 1200.0
LONG_RATE_HZ = 100.0  # samples kept of the long runs
BOUNDED_MIN_S = 900.0  # shorter runs cannot tell settling from drift: holds is None
DRIFT_PER_MIN = 0.01  # bounded estimates: drift over the last quarter below 1 % of the true value per minute
# Convergence of the error coordinates: final RMS over the last TAIL_S below these.
TAIL_S = 2.0
Z_TOL = {"z1": 0.01, "z2": 0.03, "z3": math.radians(0.5), "z4": 0.03}  # rad, rad/s, rad, rad/s
# The Lyapunov identities (33), (53) hold for continuous-time control; a 1 kHz loop adds a first-order
# sampled-data error (~1e-2 of the dissipation). The identity episodes run at the model's step h, h/2
# and h/4 over the transient and the residual is extrapolated to h -> 0 (Richardson, third order).
IDENTITY_S = 3.0
TIMESTEP_DIVISORS = (1, 2, 4)
# Measured on the paper plant (docs/claims.md): the correct law's extrapolated residual is 3e-7 (tilt)
# and 1e-8 (heading) of the dissipation integral; the smallest non-equivalent sign mutant of (26)-(30),
# (46)-(50) leaves 2.6e-4. The limit sits 30x above the first and 26x below the second.
IDENTITY_TOL = 1e-5
# Claims about the end of a run need it to outlast the transient: the validation's convergence deadline.
TRANSIENT_S = 5.0
FRACTIONS = (0.0, 0.5, 2.0)  # remark 3: initial estimates without prior information
# Remarks 3(ii), 4(ii): larger c1 (c3) and larger adaptation gains track better, at the price of
# larger velocities and effort. One gain at a time around the defaults, 10 s runs.
GAIN_AXES = {
    "heading": {"c1": (1.5, 3.0, 6.0), "gamma_heading": (0.5, 1.0, 2.0)},
    "tilt": {"c3": (5.0, 10.0, 20.0), "gamma_tilt": (1.0, 2.0, 4.0)},
}
GRID_S = 10.0
MONOTONE_REL = 1e-3  # "non-increasing" / "non-decreasing" up to this relative change

CLAIMS = {
    "theorem1-lyapunov": (
        "Theorem 1, eqs. (31)-(33)",
        "residual of V2(t) - V2(0) + integral of c1 z1^2 + c2 z2^2 - neglected dm11/dt terms, at h -> 0",
    ),
    "theorem2-lyapunov": (
        "Theorem 2, eqs. (51)-(53)",
        "residual of V4(t) - V4(0) + integral of c3 z3^2 + c4 z4^2 - neglected dvarpi/dt terms, at h -> 0",
    ),
    "theorem1-bounded": ("Theorem 1", "heading estimates and tau1 over 20 min: finite, m11_hat > 0, late drift"),
    "theorem2-bounded": ("Theorem 2", "tilt estimates and tau2 over 20 min: finite, varpi_hat > 0, late drift"),
    "tracking-converges": ("Theorems 1-2", "z1 ... z4: RMS over the last 2 s"),
    "l2-bound": ("eqs. (36), (56)", "integral of c1 z1^2 + c2 z2^2 (c3 z3^2 + c4 z4^2) against V2(0) (V4(0))"),
    "theorem3-bounded-signals": ("Theorem 3", "s and v over 20 min: growth of s, spread of v over the last 20 s"),
    "remark3-no-prior": ("Remark 3", "convergence with initial estimates at 0, 0.5 and 2 x their true values"),
    "remark-gains": (
        "Remarks 3(ii), 4(ii)",
        "integral of z1^2 (z3^2), peak |omega| (|alpha_dot|) and integral of tau1^2 (tau2^2) as c1, "
        "gamma (c3, lambda) grow",
    ),
}


# What the paper proves for its own model and our implementation must reproduce there: the Lyapunov
# identities on the paper plant (in the continuous-time limit, the terms the theorems neglect taken
# out).  Every other result is a finding, reported as holds / fails, and does not fail the run.
MUST_HOLD = ("theorem1-lyapunov", "theorem2-lyapunov")
# What a controller needs for the claims to be defined (check_controller).
STRUCTURE = ("errors", "lyapunov_parts", "config", "n_heading", "true_state", "state_names")


class ClaimsError(ValueError):
    """Input that makes the claims suite unusable (a bad --case, a model that makes a claim undefined)."""


@dataclasses.dataclass(frozen=True)
class Task:
    key: str  # which experiment this episode belongs to
    scenario: str
    plant: str
    duration_s: float
    overrides: tuple = ()  # controller overrides, as (key, value) pairs
    divisor: int = 1  # the plant steps at the model's time step / divisor


# The episodes each claim is judged on (plan's task keys, a trailing * for a family).
EVIDENCE = {
    "theorem1-lyapunov": ("identity/*",),
    "theorem2-lyapunov": ("identity/*",),
    "tracking-converges": ("main",),
    "l2-bound": ("main",),
    "theorem1-bounded": ("long", "long-noisy"),
    "theorem2-bounded": ("long", "long-noisy"),
    "theorem3-bounded-signals": ("long",),
    "remark3-no-prior": ("fraction=*",),
    "remark-gains": ("gain:*",),
}


def plan(duration_s: float | None, long_s: float | None, ids: list[str] | None = None) -> list[Task]:
    """Every episode the claims (all, or those of ids) need, on each plant."""
    short = duration_s or 20.0
    long_ = long_s or LONG_S
    grid_s = min(GRID_S, short)
    tasks = []
    for plant in PLANTS:
        for n in TIMESTEP_DIVISORS:
            tasks.append(Task(f"identity/{n}", "paper", plant, min(IDENTITY_S, short), divisor=n))
        tasks.append(Task("main", "paper", plant, short))
        tasks.append(Task("long", "paper", plant, long_))
        tasks.append(Task("long-noisy", "noisy-sensors", plant, long_))
        for f in FRACTIONS:
            tasks.append(Task(f"fraction={f:g}", "paper", plant, short, (("initial_fraction", f),)))
        for axes in GAIN_AXES.values():
            for key, values in axes.items():
                for value in values:
                    tasks.append(Task(f"gain:{key}={value:g}", "paper", plant, grid_s, ((key, value),)))
    if ids:
        wanted = [key for cid in ids for key in EVIDENCE[cid]]
        tasks = [t for t in tasks if any(t.key == w or (w.endswith("*") and t.key.startswith(w[:-1])) for w in wanted)]
    return tasks


# What a claim's scenario takes from a feature's (run --under it): the robot's physics and its signals'
# timing, not the feature's events, reference or checks. A shaped floor is refused (under_scenario).
UNDER_FIELDS = ("sensor_timing", "drivetrain", "friction")


def under_scenario(name: str | None):
    """The feature scenario the claims run under (None: none); ClaimsError for one the claims cannot
    take: a shaped floor (the analytic plants' is flat) or randomised parameters (a claim compares
    episodes of one robot)."""
    if name is None:
        return None
    from wipmj import scenario

    sc = scenario.load(name)
    if sc.shaped_floor or sc.randomise:
        raise ClaimsError(
            f"--under {name!r}: a slope, ramp, rough ground or [randomise] cannot carry the claims (they compare "
            "episodes of one robot on every plant); a feature with [sensor_timing], [drivetrain], "
            "[actuator_delay] or [ground] friction can"
        )
    return sc


def with_feature(sc, under):
    """A claim's scenario with the feature's physics and timing (UNDER_FIELDS, its actuator delay)."""
    if under is None:
        return sc
    changes = {f: getattr(under, f) for f in UNDER_FIELDS if getattr(under, f) is not None}
    if "actuator_delay" in under.faults:
        changes["faults"] = {**sc.faults, "actuator_delay": under.faults["actuator_delay"]}
    return dataclasses.replace(sc, **changes)


def run_task(task: Task, model_path: str | None, engine: str = "auto", controller: str = CONTROLLER, feature=None):
    """Worker: one episode of the controller (no logs), under a feature scenario (under_scenario) if given."""
    from wipmj import assembly, scenario
    from wipmj.loop.runner import MAX_KEPT_SAMPLES, run_episode

    sc = with_feature(scenario.replace_duration(scenario.load(task.scenario), task.duration_s), feature)
    plant, ctrl = assembly.build(task.plant, model_path, controller, sc, dict(task.overrides), task.divisor)
    # The long runs' drift needs no more than 100 samples a second (the parent holds every episode).
    keep = int(task.duration_s * LONG_RATE_HZ) + 1 if task.key.startswith("long") else MAX_KEPT_SAMPLES
    ep = run_episode(plant, ctrl, sc, engine=engine, keep=keep)
    ep.sensors, ep.qpos, ep.qvel, ep.normal_forces = (a[:0] for a in (ep.sensors, ep.qpos, ep.qvel, ep.normal_forces))
    return task, ep


def check_controller(controller: str, model_path: str | None) -> None:
    """ClaimsError unless the controller has the paper law's structure: the claims evaluate its own
    tracking errors (19)-(21), (39)-(41) and Lyapunov functions (31), (51) over its paper-law states."""
    from controllers import laws
    from wipmj import catalog
    from wipmj.robot import model

    ctrl = catalog.make_controller(controller, model.extract_params(model.load_model(model_path)), {})
    missing = [a for a in STRUCTURE if not hasattr(ctrl, a)]
    config = getattr(ctrl, "config", None)
    missing += [f"config.{c}" for c in ("c1", "c2", "c3", "c4") if config is not None and not hasattr(config, c)]
    if missing or tuple(ctrl.state_names) != laws.PAPER_NAMES:
        have = (
            f"it lacks {', '.join(missing)}" if missing else f"its states are {', '.join(ctrl.state_names) or 'none'}"
        )
        raise ClaimsError(
            f"controller {controller!r}: the claims need the paper law's structure (states "
            f"{', '.join(laws.PAPER_NAMES)}; errors(), lyapunov_parts(), config.c1-c4, e.g. a subclass of "
            f"controllers.AdaptiveBackstepping); {have}"
        )


def check_model(model_path: str | None) -> None:
    """ClaimsError if the robot's parameters make the paper's quantities undefined."""
    from wipmj.robot import model

    p = model.extract_params(model.load_model(model_path))
    if not p.m23 > 0:
        raise ClaimsError(f"M L = {p.m23:g}: the paper's varpi = m22 m33/(M L cos a) - M L cos a needs M L > 0")
    if not p.m22 * p.m33 - p.m23**2 > 0:
        raise ClaimsError("m22 m33 - (M L)^2 <= 0: varpi(0) must be positive for the paper's tilt design")


# --- what is measured ------------------------------------------------------------------------


def lyapunov_series(ctrl, ep) -> dict:
    """V2(t), V4(t) from the true state and estimates, and the integrals of what the theorems neglect.

    The neglected part is dV/dt through m11(alpha), varpi(alpha) alone (z and estimates fixed):
    N = dV/dalpha|truth * alpha_dot, by central differences.
    """
    truth, ref, x = ep.truth.T, ep.reference.T, ep.estimates.T
    zeta, zeta_dot = truth[:3], truth[3:]
    rt, ra = (ref[0], ref[1], ref[2]), (ref[3], ref[4], ref[5])
    z = ctrl.errors(zeta, zeta_dot, rt, ra, x)
    alpha = zeta[2]
    v2, v4 = ctrl.lyapunov_parts(alpha, z, x)
    h = 1e-6
    up, down = ctrl.lyapunov_parts(alpha, z, x, alpha + h), ctrl.lyapunov_parts(alpha, z, x, alpha - h)
    dt = float(ep.t[1] - ep.t[0]) if ep.n > 1 else 0.0

    def integral(rate):  # trapezoid, from 0 to each sample
        return np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * dt)])

    cfg = ctrl.config
    out = {"t": ep.t, "z": z, "V2": v2, "V4": v4}
    for name, i, v, (ca, cb), (ia, ib) in (
        ("2", 0, v2, (cfg.c1, cfg.c2), (0, 1)),
        ("4", 1, v4, (cfg.c3, cfg.c4), (2, 3)),
    ):
        out[f"N{name}"] = integral((up[i] - down[i]) / (2 * h) * zeta_dot[2])
        out[f"D{name}"] = integral(ca * z[ia] ** 2 + cb * z[ib] ** 2)  # the dissipation, (33) and (53)
        # The theorem's identity V_dot = -sum c z^2 + neglected, integrated: zero up to the sampled-data
        # error on the model it was derived for, the model error elsewhere.
        out[f"R{name}"] = v - v[0] - out[f"N{name}"] + out[f"D{name}"]
    return out


def identity(ctrl, runs: dict) -> dict | None:
    """The identity residuals of episodes at time steps h / n (runs: n -> episode), on h's samples,
    and their continuous-time limit R_inf = (8 R(h/4) - 6 R(h/2) + R(h)) / 3 (the residual is a series
    in h from the first order on: Richardson extrapolation removes the first two terms).

    None without every episode.  Keys: t, and per subsystem k in (2, 4): R{k} (at h), Rinf{k}, D{k}
    (the dissipation integral at h / 4, on h's samples).
    """
    if any(runs.get(n) is None or runs[n].n < 2 for n in TIMESTEP_DIVISORS):
        return None
    series = {n: lyapunov_series(ctrl, runs[n]) for n in TIMESTEP_DIVISORS}
    length = min(len(series[n]["t"][::n]) for n in TIMESTEP_DIVISORS)
    on_h = {n: {k: v[::n][:length] for k, v in series[n].items() if k != "z"} for n in TIMESTEP_DIVISORS}
    out = {"t": on_h[1]["t"]}
    for k in ("2", "4"):
        r1, r2, r4 = (on_h[n][f"R{k}"] for n in TIMESTEP_DIVISORS)
        out[f"R{k}"], out[f"Rinf{k}"], out[f"D{k}"] = r1, (8 * r4 - 6 * r2 + r1) / 3, on_h[4][f"D{k}"]
        out[f"V{k}"], out[f"N{k}"] = on_h[1][f"V{k}"], on_h[1][f"N{k}"]
    return out


def largest_rise(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(largest rise of y above its running minimum, when it peaks)."""
    if len(y) == 0:
        return math.nan, math.nan
    rise = y - np.minimum.accumulate(y)
    i = int(np.argmax(rise))
    return float(rise[i]), float(t[i])


def _claim(cid, plant, scenario, holds, detail, figure, **measured) -> dict:
    eq, what = CLAIMS[cid]
    return {
        "id": cid,
        "equation": eq,
        "measured": what,
        "plant": plant,
        "scenario": scenario,
        "holds": holds,
        "detail": detail,
        "figure": figure,
        "values": measured,
    }


def evaluate(episodes: dict, ctrl_for, figures: dict[str, str]) -> list[dict]:
    """The claim rows, per claim and plant (episodes keyed by (task key, plant))."""
    rows = []
    for plant in PLANTS:
        ep = episodes.get(("main", plant))
        ctrl = ctrl_for(plant, ())
        series = lyapunov_series(ctrl, ep) if ep is not None and ep.n > 1 else None
        runs = {n: episodes.get((f"identity/{n}", plant)) for n in TIMESTEP_DIVISORS}
        rows.extend(_lyapunov(plant, runs, identity(ctrl, runs), figures))
        rows.append(_tracking(plant, ep, series, figures.get("tracking-converges")))
        rows.extend(_l2(plant, ep, series, ctrl, figures.get("l2-bound")))
        for key, scenario in (("long", "paper"), ("long-noisy", "noisy-sensors")):
            rows.extend(_bounded(plant, scenario, episodes.get((key, plant)), ctrl, figures))
        rows.append(_signals(plant, episodes.get(("long", plant)), figures.get("theorem3-bounded-signals")))
        rows.append(_no_prior(plant, episodes, figures.get("remark3-no-prior")))
        rows.append(_gains(plant, episodes, ctrl_for, figures.get("remark-gains")))
    return rows


def _lyapunov(plant, runs, ident, figures) -> list[dict]:
    """Theorems 1, 2: V_dot = -sum c z^2 (33), (53), integrated, in the continuous-time limit."""
    rows = []
    for cid, k, gains in (
        ("theorem1-lyapunov", "2", "c1 z1^2 + c2 z2^2"),
        ("theorem2-lyapunov", "4", "c3 z3^2 + c4 z4^2"),
    ):
        if ident is None:
            rows.append(_claim(cid, plant, "paper", None, "identity episodes missing", figures.get(cid)))
            continue
        statuses = {n: ep.status for n, ep in runs.items()}
        v, dissipation = ident[f"V{k}"], float(ident[f"D{k}"][-1])
        scale = dissipation if dissipation > 0 else math.nan  # nothing dissipated: no relative residual
        limit, native = float(np.abs(ident[f"Rinf{k}"]).max()), float(np.abs(ident[f"R{k}"]).max())
        rise, when = largest_rise(ident["t"], v - ident[f"N{k}"])
        ok = all(st == "ok" for st in statuses.values())
        holds = ok and dissipation > 0 and limit <= IDENTITY_TOL * dissipation
        saturated = any(bool(ep.saturated.any()) for ep in runs.values())
        window = float(ident["t"][-1])
        rows.append(
            _claim(
                cid,
                plant,
                "paper",
                holds,
                f"over {window:.1f} s: residual at h -> 0 {limit:.2g} = {limit / scale:.1e} of the integral of "
                f"{gains} = {dissipation:.4g} (limit {IDENTITY_TOL:.0e}); at the model's step {native:.2g} "
                f"({native / scale:.1e}); V{k}(0) = {float(v[0]):.4g}, V{k} - neglected rises by at most "
                f"{rise:.3g} (t = {when:.2f} s)"
                + ("" if ok else f"; episodes {statuses}")
                + ("; motors saturated (the identity assumes they do not)" if saturated else ""),
                figures.get(cid),
                residual_limit=limit,
                residual_native=native,
                dissipation=dissipation,
                relative_residual=limit / scale,
                tolerance=IDENTITY_TOL,
                window_s=window,
                V0=float(v[0]),
                largest_rise=rise,
                largest_rise_t_s=when,
                neglected_integral=float(ident[f"N{k}"][-1]),
                status={str(n): st for n, st in statuses.items()},
            )
        )
    return rows


def _tail(ep) -> np.ndarray:
    return ep.t >= ep.t_end_s - TAIL_S


def _tracking(plant, ep, series, figure) -> dict:
    if series is None:
        return _claim("tracking-converges", plant, "paper", None, "no episode", figure)
    tail = _tail(ep)
    rms = {k: float(np.sqrt(np.mean(series["z"][i][tail] ** 2))) for i, k in enumerate(Z_TOL)}
    holds = ep.status == "ok" and all(rms[k] <= Z_TOL[k] for k in Z_TOL)
    detail = ", ".join(f"{k} {rms[k]:.1e} (<= {Z_TOL[k]:.1e})" for k in Z_TOL) + f" over the last {TAIL_S:g} s"
    if ep.status == "ok" and ep.t_end_s < TRANSIENT_S + TAIL_S:
        holds = None
        detail = (
            f"too short: the last {TAIL_S:g} s of {ep.t_end_s:g} s are within the {TRANSIENT_S:g} s transient; "
            + detail
        )
    return _claim(
        "tracking-converges", plant, "paper", holds, detail, figure, **{f"rms_{k}": v for k, v in rms.items()}
    )


def _l2(plant, ep, series, ctrl, figure) -> list[dict]:
    """int_0^T sum c_i z_i^2 dt <= V(0) - V(T) <= V(0): integrating V_dot <= -sum c z^2, any z(0)."""
    if series is None:
        return [_claim("l2-bound", plant, "paper", None, "no episode", figure)]
    rows = []
    for sub, k in (("heading", "2"), ("tilt", "4")):
        integral = float(series[f"D{k}"][-1])
        v0, v_end, neglected = float(series[f"V{k}"][0]), float(series[f"V{k}"][-1]), float(series[f"N{k}"][-1])
        tight = v0 - v_end + neglected  # what the integrated identity says the integral is
        holds = ep.status == "ok" and integral <= v0
        row = _claim(
            "l2-bound",
            plant,
            "paper",
            holds,
            f"{sub}: integral {integral:.4g} vs V{k}(0) = {v0:.4g} (ratio {integral / v0:.3f}: V{k}(0) is mostly "
            f"parameter terms that never dissipate); vs the tight form V{k}(0) - V{k}(T) + neglected = {tight:.4g} "
            f"(ratio {integral / tight:.3f}; at h -> 0 this is theorem{1 if k == '2' else 2}-lyapunov)",
            figure,
            subsystem=sub,
            integral=integral,
            V0=v0,
            tightness=integral / v0,
            tight_form=tight,
            tight_ratio=integral / tight,
        )
        rows.append(row)
    return rows


def _bounded(plant, scenario, ep, ctrl, figures) -> list[dict]:
    rows = []
    for cid, part in (
        ("theorem1-bounded", slice(0, ctrl.n_heading)),
        ("theorem2-bounded", slice(ctrl.n_heading, None)),
    ):
        if ep is None or ep.n < 2:
            rows.append(_claim(cid, plant, scenario, None, "no episode", figures.get(cid)))
            continue
        names = ep.estimate_names[part]
        x = ep.estimates[:, part]
        tau = ep.tau_generalized[:, 0 if cid == "theorem1-bounded" else 1]
        truth = ctrl.true_state[part]
        inertia = "m11" if cid == "theorem1-bounded" else "varpi"
        k = names.index(inertia)
        x_min = min(float(ctrl.initial_state()[part][k]), float(x[:, k].min()))  # the record starts after one update
        late = ep.t >= 0.75 * ep.t_end_s
        slope = np.polyfit(ep.t[late], x[late], 1)[0] if late.sum() > 2 else np.full(len(names), np.nan)
        # share of the true value per minute; of the estimate's largest magnitude where the true value is 0
        # (a robot without hinge friction: the friction estimates adapt from 0, docs/claims.md)
        scale = np.where(truth != 0, np.abs(truth), np.abs(x).max(axis=0))
        with np.errstate(divide="ignore", invalid="ignore"):
            drift = np.where(scale > 0, np.abs(slope) * 60.0 / scale, 0.0)
        worst = int(np.nanargmax(drift)) if np.isfinite(drift).any() else 0
        finite = bool(np.all(np.isfinite(x)) and np.all(np.isfinite(tau)))
        holds = ep.status == "ok" and finite and x_min > 0 and bool(np.all(drift <= DRIFT_PER_MIN))
        short = ep.status == "ok" and ep.t_end_s < BOUNDED_MIN_S
        if short:
            holds = None  # evidence too short, whatever the numbers say
        rows.append(
            _claim(
                cid,
                plant,
                scenario,
                holds,
                (
                    f"too short to tell settling from drift ({ep.t_end_s:.0f} s < {BOUNDED_MIN_S:.0f} s); "
                    if short
                    else ""
                )
                + f"{ep.status} over {ep.t_end_s:.0f} s; min {inertia}_hat {x_min:.4g}; peak |tau| "
                f"{np.abs(tau).max():.3g}; largest drift over the last quarter {names[worst]} "
                f"{100 * drift[worst]:.2f} %/min of its true value"
                + (" (0: of its largest magnitude)" if truth[worst] == 0 else "")
                + f" (limit {100 * DRIFT_PER_MIN:.0f})",
                figures.get(cid),
                min_inertia_estimate=x_min,
                peak_abs_tau=float(np.abs(tau).max()),
                drift_per_min={n: float(d) for n, d in zip(names, drift)},
                final={n: float(v) for n, v in zip(names, x[-1])},
                true={n: float(v) for n, v in zip(names, truth)},
                status=ep.status,
            )
        )
    return rows


def _signals(plant, ep, figure) -> dict:
    if ep is None or ep.n < 2:
        return _claim("theorem3-bounded-signals", plant, "paper", None, "no episode", figure)
    late = ep.t >= ep.t_end_s - 20.0
    s, v = ep.truth[:, 1], ep.truth[:, 4]
    growth = float(np.polyfit(ep.t[late], s[late], 1)[0])  # m/s over the last 20 s
    spread = float(np.ptp(v[late]))
    # s grows without bound when it keeps growing linearly at a speed that does not decay to zero.
    unbounded = abs(growth) > 0.01 and spread < 0.5 * abs(growth)
    holds = ep.status == "ok" and not unbounded
    return _claim(
        "theorem3-bounded-signals",
        plant,
        "paper",
        holds,
        f"s grows at {growth:.3f} m/s over the last 20 s (s = {s[-1]:.2f} m at {ep.t_end_s:.0f} s); "
        f"v spans {spread:.3f} m/s there, final {v[-1]:.3f} m/s" + (": s is unbounded" if unbounded else ""),
        figure,
        s_growth_m_s=growth,
        v_spread_late_m_s=spread,
        final_s_m=float(s[-1]),
        final_v_m_s=float(v[-1]),
    )


def _no_prior(plant, episodes, figure) -> dict:
    if any((f"fraction={f:g}", plant) not in episodes for f in FRACTIONS):
        return _claim("remark3-no-prior", plant, "paper", None, "episodes missing", figure)
    times = {}
    for f in FRACTIONS:
        ep = episodes.get((f"fraction={f:g}", plant))
        times[f] = metrics.time_to_converge(ep) if ep is not None else None
    holds = all(t is not None for t in times.values())
    short = min(ep.t_end_s for f in FRACTIONS if (ep := episodes.get((f"fraction={f:g}", plant))) is not None)
    if short < TRANSIENT_S:
        holds = None  # convergence is judged by the 5 s deadline: a shorter run cannot show it
    return _claim(
        "remark3-no-prior",
        plant,
        "paper",
        holds,
        ("" if holds is not None else f"too short ({short:g} s < {TRANSIENT_S:g} s); ")
        + "t_converge "
        + ", ".join(f"{f:g}x: {'never' if t is None else f'{t:.2f} s'}" for f, t in times.items()),
        figure,
        t_converge_s={f"{f:g}": t for f, t in times.items()},
    )


def gain_measures(ep, subsystem: str) -> dict:
    """Tracking (integral of the squared error), peak velocity (|omega|, |alpha_dot|) and effort
    (integral of tau^2) of one subsystem over an episode: what Remarks 3(ii), 4(ii) trade."""
    dt = float(ep.t[1] - ep.t[0])
    heading = subsystem == "heading"
    error = ep.truth[:, 0] - ep.reference[:, 0] if heading else ep.truth[:, 2] - ep.reference[:, 3]
    rate, tau = ep.truth[:, 3 if heading else 5], ep.tau_generalized[:, 0 if heading else 1]
    return {
        "tracking": float(np.sum(error**2) * dt),
        "velocity": float(np.abs(rate).max()),
        "effort": float(np.sum(tau**2) * dt),
    }


def _monotone(values: list[float], sign: int) -> bool:
    """Non-increasing (sign -1) or non-decreasing (sign +1) up to MONOTONE_REL."""
    return all(sign * (b - a) >= -MONOTONE_REL * max(abs(a), abs(b)) for a, b in zip(values, values[1:]))


def _gains(plant, episodes, ctrl_for, figure) -> dict:
    """Larger gains: tracking error down, velocity and effort up, along each gain of each subsystem."""
    values, detail, holds, reason = {}, [], True, None
    for subsystem, axes in GAIN_AXES.items():
        for key, grid in axes.items():
            eps = [episodes.get((f"gain:{key}={v:g}", plant)) for v in grid]
            if any(ep is None or ep.n < 2 for ep in eps):
                return _claim("remark-gains", plant, "paper", None, "episodes missing", figure)
            if any(getattr(ctrl_for(plant, ((key, v),)).config, key, None) != v for v in grid):
                reason = f"the controller does not take {key} from its [controller] table"
            if any(ep.status != "ok" for ep in eps):
                holds = False
            measured = [gain_measures(ep, subsystem) for ep in eps]
            trend = {m: [x[m] for x in measured] for m in ("tracking", "velocity", "effort")}
            better = _monotone(trend["tracking"], -1)
            costlier = _monotone(trend["velocity"], +1) and _monotone(trend["effort"], +1)
            holds = holds and better and costlier
            values[key] = {"values": list(grid), **trend, "statuses": [ep.status for ep in eps]}
            detail.append(
                f"{key} {grid[0]:g}->{grid[-1]:g}: tracking {trend['tracking'][0]:.3g}->{trend['tracking'][-1]:.3g} "
                f"({'better' if better else 'not monotone'}), velocity {trend['velocity'][0]:.3g}->"
                f"{trend['velocity'][-1]:.3g}, effort {trend['effort'][0]:.3g}->{trend['effort'][-1]:.3g} "
                f"({'costlier' if costlier else 'not both rising'})"
            )
    if reason:
        return _claim("remark-gains", plant, "paper", None, reason, figure)
    return _claim("remark-gains", plant, "paper", holds, "; ".join(detail), figure, **values)


# --- the suite -------------------------------------------------------------------------------


def run(
    out_dir: Path,
    model_path: str | None,
    jobs: int,
    ids: list[str] | None = None,
    duration_s: float | None = None,
    long_s: float | None = None,
    progress=sys.stderr,
    engine: str = "auto",
    controller: str = CONTROLLER,
    draw=None,
    under: str | None = None,
    figures: str = "all",
) -> dict:
    """Run every episode, evaluate the claims, and with draw(episodes, ctrl_for, figures directory,
    claim ids, jobs=jobs) -> {claim id: file name} (claim_plots.plot_all, which reads this module) write the
    figures of all claims, of those that do not hold (figures="failed") or none; returns the report."""
    from wipmj import catalog, scenario
    from wipmj.robot import model, plants
    from wipmj.studies import FIGURES

    if figures not in FIGURES:
        raise ValueError(f"figures {figures!r}: expected one of {', '.join(FIGURES)}")

    check_model(model_path)
    check_controller(controller, model_path)
    feature = under_scenario(under)
    tasks = sorted(plan(duration_s, long_s, ids), key=lambda t: -t.duration_s)  # long ones first: balanced workers
    episodes = {}
    start = time.time()
    shown = bar(len(tasks), "claims", enabled=progress is not None and progress is not False)
    with shown, workers.pool(workers.cap(jobs, len(tasks))) as pool:
        futures = [pool.submit(run_task, t, model_path, engine, controller, feature) for t in tasks]
        for fut in workers.completed(futures):
            task, ep = fut.result()
            episodes[(task.key, task.plant)] = ep
            shown.set_postfix_str(f"{task.key} on {task.plant}: {ep.status}")
            shown.update(1)
    params = {}

    def ctrl_for(plant, overrides):
        if plant not in params:
            sc = with_feature(scenario.load("paper"), feature)
            params[plant] = plants.make_plant(plant, model_path, sc).params
        return catalog.make_controller(controller, params[plant], dict(overrides))

    rows = evaluate(episodes, ctrl_for, {})
    if ids:
        rows = [r for r in rows if r["id"] in ids]
    if draw is not None and figures != "none":
        figures_dir = out_dir / "figures"
        figures_dir.mkdir(parents=True, exist_ok=True)
        drawn = draw(episodes, ctrl_for, figures_dir,
                     {r["id"] for r in rows if figures == "all" or r["holds"] is False}, jobs=jobs)  # fmt: skip
        for r in rows:
            r["figure"] = f"figures/{drawn[r['id']]}" if r["id"] in drawn else None
    must_hold = [r for r in rows if r["holds"] is False and r["plant"] == "paper" and r["id"] in MUST_HOLD]
    model_file = Path(model_path) if model_path else model.DEFAULT_MODEL
    return {
        "schema": "wipmj.claims/1",
        "suite": "claims",
        "controller": controller,
        "model": str(model_file),
        "under": under,  # the feature scenario the claims ran under (None: the paper's ideal robot)
        "elapsed_s": time.time() - start,
        "criteria": {
            "z_tol": Z_TOL,
            "tail_s": TAIL_S,
            "identity_tol": IDENTITY_TOL,
            "identity_s": IDENTITY_S,
            "timestep_divisors": TIMESTEP_DIVISORS,
            "drift_per_min": DRIFT_PER_MIN,
            "fractions": FRACTIONS,
            "gain_axes": GAIN_AXES,
        },
        "claims": rows,
        "must_hold": [f"{c} on paper" for c in MUST_HOLD],
        "passed": not must_hold,
        "figures": figures,
    }


def table(report: dict) -> str:
    """claim -> equation -> result on each plant."""
    by = {}
    for r in report["claims"]:
        by.setdefault((r["id"], r["scenario"]), {}).setdefault(r["plant"], []).append(r["holds"])

    def word(v):
        vals = [x for x in v if x is not None]
        if not vals:
            return "n/a"
        return "holds" if all(vals) else "FAILS"

    head = f"{'claim':26s} {'equation':26s} {'scenario':14s} " + " ".join(f"{p:8s}" for p in PLANTS)
    lines = [head, "-" * len(head)]
    for (cid, sc), res in by.items():
        lines.append(
            f"{cid:26s} {CLAIMS[cid][0]:26s} {sc:14s} " + " ".join(f"{word(res.get(p, [])):8s}" for p in PLANTS)
        )
    return "\n".join(lines)


def markdown(report: dict) -> str:
    """report.md: the reproduction table, then one line per claim and plant with its measurement."""
    out = [
        "# wipmj validate — suite `claims`: the paper's claims about its own law",
        "",
        f"Controller `{report['controller']}`"
        + (" (the paper's law, docs/controller.md)" if report["controller"] == CONTROLLER else "")
        + f"; model `{report['model']}`"
        + (
            f"; under `{report['under']}` (its sensor timing, drivetrain, actuator delay, friction)"
            if report.get("under")
            else ""
        )  # fmt: skip
        + ". Criteria and their reasoning: docs/claims.md.",
        "",
        "```",
        table(report),
        "```",
        "",
        "| claim | equation | plant | scenario | result | measured | figure |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in report["claims"]:
        result = {True: "holds", False: "**fails**", None: "n/a"}[r["holds"]]
        fig = f"![]({r['figure']})" if r.get("figure") else "-"
        out.append(
            f"| {r['id']} | {r['equation']} | {r['plant']} | {r['scenario']} | {result} | {r['detail']} | {fig} |"
        )
    return "\n".join(out) + "\n"
