"""Throughput benchmark (``wipmj bench``, ``scripts/bench.py``): ratios measured side by side.

Each figure is the median of `repeats` runs, interleaved (raw, closed loop, logged, analytic,
batch raw, batch closed loop, then again), so machine noise hits all of them alike.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import mujoco
import mujoco.batch
import numpy as np

from wipmj import batch, catalog, model, plants, rolling, scenario
from wipmj.runner import run_episode


def _raw(mj: mujoco.MjModel, steps: int) -> float:
    p = model.extract_params(mj)
    d = mujoco.MjData(mj)
    rolling.set_state(mj, d, p, rolling.Indices(mj), np.zeros(3), np.zeros(3), p.R)
    mujoco.mj_forward(mj, d)
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(mj, d)
    return steps / (time.perf_counter() - t0)


def _episode(
    plant_name: str, seconds: float, mcap: Path | None = None, log_rate: float | None = None, engine: str = "auto"
):
    """(steps/s, episode, plant) of one paper-scenario episode of the paper's law."""
    from wipmj.cli import episode_sinks

    sc = scenario.replace_duration(scenario.load("paper"), seconds)
    plant = plants.make_plant(plant_name)
    ctrl = catalog.make_controller("backstepping", plant.params)
    sinks = episode_sinks(None, plant, ctrl, sc, mcap_path=mcap, log_rate=log_rate) if mcap else []
    t0 = time.perf_counter()
    ep = run_episode(plant, ctrl, sc, sinks=sinks, engine=engine)
    for s in sinks:
        s.close()
    return ep.n / (time.perf_counter() - t0), ep, plant


def _replay(ep, plant) -> float:
    """Steps/s of an open-loop replay of the episode's own wheel torques, compiled, from the same start."""
    from wipmj import engine

    sc = scenario.replace_duration(scenario.load("paper"), ep.t_end_s)
    plant.reset(sc.zeta0, sc.zeta_dot0)
    tau = np.ascontiguousarray(ep.tau_wheels)
    m, d = plant.model, plant.data
    t0 = time.perf_counter()
    engine.replay(m._address, d._address, d.ctrl, plant._act[0], plant._act[1], tau)
    return len(tau) / (time.perf_counter() - t0)


def _batch_raw(mj: mujoco.MjModel, n: int, steps: int, nthread: int) -> float:
    b = mujoco.batch.Batch(mj, n, nthread=nthread, persistent=True)
    b.reset()
    t0 = time.perf_counter()
    b.step(nstep=steps)
    return n * steps / (time.perf_counter() - t0)


def _batch_closed(n: int, seconds: float, nthread: int) -> tuple[float, float]:
    """Closed-loop sim-steps/s (set-up included) and the share of the loop spent in mujoco.batch stepping."""
    sc = scenario.replace_duration(scenario.load("paper"), seconds)
    rng = np.random.default_rng(0)
    variants = [batch.Variant(alpha0_deg=float(a)) for a in rng.uniform(5, 15, n)]
    timings: dict = {}
    t0 = time.perf_counter()
    batch.run_batch(sc, "backstepping", variants, nthread=nthread, timings=timings)
    return timings["sim_steps"] / (time.perf_counter() - t0), timings["physics_s"] / timings["loop_s"]


def run(repeats: int = 3, seconds: float = 20.0, n_batch: int = 256, nthread: int = 2) -> dict:
    """All throughput figures and their ratios (JSON-ready)."""
    mj = model.load_model()
    keys = ("raw", "closed", "replay", "python", "logged", "logged100", "analytic", "batch_raw", "batch", "share")
    runs: dict[str, list[float]] = {k: [] for k in keys}
    _episode("mujoco", 0.1)  # load the compiled engine before timing anything
    _episode("full", 0.1)
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeats):
            runs["raw"].append(_raw(mj, int(seconds * 1000)))
            rate, ep, plant = _episode("mujoco", seconds)
            runs["closed"].append(rate)
            runs["replay"].append(_replay(ep, plant))
            runs["python"].append(_episode("mujoco", seconds, engine="python")[0])
            runs["logged"].append(_episode("mujoco", seconds, Path(tmp) / "bench.mcap")[0])
            runs["logged100"].append(_episode("mujoco", seconds, Path(tmp) / "bench100.mcap", log_rate=100.0)[0])
            runs["analytic"].append(_episode("full", seconds)[0])
            runs["batch_raw"].append(_batch_raw(mj, n_batch, 2000, nthread))
            rate, share = _batch_closed(n_batch, 2.0, nthread)
            runs["batch"].append(rate)
            runs["share"].append(share)
    med = {k: statistics.median(v) for k, v in runs.items()}
    return {
        "raw_steps_per_s": med["raw"],
        "closed_loop_steps_per_s": med["closed"],
        "replay_steps_per_s": med["replay"],
        "python_closed_loop_steps_per_s": med["python"],
        "logged_steps_per_s": med["logged"],
        "logged_100hz_steps_per_s": med["logged100"],
        "analytic_steps_per_s": med["analytic"],
        "batch_raw_steps_per_s": med["batch_raw"],
        "batch_closed_loop_steps_per_s": med["batch"],
        # The compiled closed loop against the physics work alone (the same torques replayed open loop).
        "closed_loop_vs_replay": med["closed"] / med["replay"],
        "python_closed_loop_ratio": med["python"] / med["replay"],
        "analytic_vs_mujoco": med["analytic"] / med["closed"],
        "closed_loop_ratio": med["closed"] / med["raw"],
        "logged_ratio": med["logged"] / med["raw"],
        "logged_100hz_ratio": med["logged100"] / med["raw"],
        "batch_ratio": med["batch"] / med["batch_raw"],
        # Raw stepping starts at rest; in the closed loop the contact solver works harder per step, so the
        # share of the loop spent inside mujoco.batch is the fairer measure of our own overhead.
        "batch_physics_share": med["share"],
        "settings": {
            "repeats": repeats,
            "episode_s": seconds,
            "n_batch": n_batch,
            "nthread": nthread,
            "batch_episode_s": 2.0,
            "controller": "backstepping",
            "scenario": "paper",
            "engine": "compiled (wipmj.engine) unless named python",
        },
    }
