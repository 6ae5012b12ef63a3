"""Throughput benchmark (``wipmj bench``, ``scripts/bench.py``): ratios measured side by side.

Each figure is the median of `repeats` runs, interleaved (raw, closed loop, logged, analytic,
batch raw, batch closed loop, then again), so machine noise hits all of them alike; each ratio is
the median of the repeats' own ratios, its two figures measured side by side.
"""

from __future__ import annotations

import concurrent.futures
import statistics
import tempfile
import time
from pathlib import Path

import mujoco
import mujoco.batch
import numpy as np

from wipmj import assembly, scenario
from wipmj.loop import batch
from wipmj.loop.runner import run_episode
from wipmj.robot import model, rolling


def _raw(mj: mujoco.MjModel, steps: int) -> float:
    p = model.extract_params(mj)
    d = mujoco.MjData(mj)
    rolling.set_state(mj, d, p, rolling.Indices(mj), np.zeros(3), np.zeros(3), p.R)
    mujoco.mj_forward(mj, d)
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(mj, d)
    return steps / (time.perf_counter() - t0)


# Users' controllers, loaded as a user's are (FILE.py:NAME): the PD balancer as a LawController (its
# law compiled into the loop) and as a plain protocol object (asked as Python at each control tick of
# the compiled loop). In a source tree.
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
PLUGIN_COMPILED = f"{EXAMPLES / 'pd_compiled.py'}:PdCompiled"
PLUGIN_PYTHON = f"{EXAMPLES / 'pd_balancer.py'}:PdBalancer"


def _episode(
    plant_name: str, seconds: float, mcap: Path | None = None, log_rate: float | None = None, engine: str = "auto",
    controller: str = "backstepping",
):  # fmt: skip
    """(steps/s, episode, plant) of one paper-scenario episode of the paper's law (or `controller`)."""
    sc = scenario.replace_duration(scenario.load("paper"), seconds)
    plant, ctrl = assembly.build(plant_name, None, controller, sc)
    sinks = assembly.episode_sinks(None, plant, ctrl, sc, mcap_path=mcap, log_rate=log_rate) if mcap else []
    t0 = time.perf_counter()
    ep = run_episode(plant, ctrl, sc, sinks=sinks, engine=engine)
    for s in sinks:
        s.close()
    return ep.n_steps / (time.perf_counter() - t0), ep, plant


def _replay(ep, plant) -> float:
    """Steps/s of an open-loop replay of the episode's own wheel torques, compiled, from the same start."""
    from wipmj.loop import engine

    sc = scenario.replace_duration(scenario.load("paper"), ep.t_end_s)
    plant.reset(sc.zeta0, sc.zeta_dot0)
    tau = np.ascontiguousarray(ep.tau_wheels)
    m, d = plant.model, plant.data
    t0 = time.perf_counter()
    engine.replay(m._address, d._address, d.ctrl, *plant.actuator_ids, tau)
    return len(tau) / (time.perf_counter() - t0)


def _batch(n: int, seconds: float, nthread: int, replay: bool = False) -> float:
    """Sim-steps/s of n paper episodes of the paper's law on nthread threads (compiled engine, set-up
    included), or of the open-loop replay of their own torques (replay=True, the physics work alone)."""
    from wipmj.loop import engine

    sc = scenario.replace_duration(scenario.load("paper"), seconds)
    rng = np.random.default_rng(0)
    variants = [batch.Variant(alpha0_deg=float(a)) for a in rng.uniform(5, 15, n)]
    if not replay:
        timings: dict = {}
        t0 = time.perf_counter()
        batch.run_batch(sc, "backstepping", variants, nthread=nthread, timings=timings)
        return timings["sim_steps"] / (time.perf_counter() - t0)
    jobs = []
    for v in variants:  # record each episode's torques, then replay them all from the same starts
        rate, ep, plant = _episode_variant(sc, v)
        jobs.append((plant, np.ascontiguousarray(ep.tau_wheels)))

    def go(job):
        plant, tau = job
        plant.reset(sc.zeta0, sc.zeta_dot0)
        engine.replay(plant.model._address, plant.data._address, plant.data.ctrl, *plant.actuator_ids, tau)
        return len(tau)

    t0 = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(nthread) as pool:
        steps = sum(pool.map(go, jobs))
    return steps / (time.perf_counter() - t0)


def _episode_variant(sc, v):
    plant, ctrl, vsc = batch.variant_episode(model.load_model(), sc, "backstepping", v)
    t0 = time.perf_counter()
    ep = run_episode(plant, ctrl, vsc)
    return ep.n_steps / (time.perf_counter() - t0), ep, plant


def _vector_env(num_envs: int = 8, steps: int = 500, threads: int = 2) -> float:
    """Env steps/s of the Gymnasium vector environment (100 Hz actions: 10 physics steps each) under a
    vectorised PD balancer on the observed tilt (cheap, so the environment's cost is what is timed)."""
    from wipmj.gym_env import WheeledPendulumVectorEnv

    venv = WheeledPendulumVectorEnv(num_envs, threads=threads, scenario="paper", plant="mujoco")
    p = venv.envs[0].plant.params
    k_alpha, k_rate = 2.0 * p.m22 * p.g, 0.3 * p.m22 * p.g
    obs, _ = venv.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        wheel = 0.5 * p.R * (k_alpha * obs[:, 2] + k_rate * obs[:, 5])
        obs, *_ = venv.step(np.column_stack([wheel, wheel]))
    rate = num_envs * steps / (time.perf_counter() - t0)
    venv.close()
    return rate


# --- whole studies against their episodes run bare ---------------------------------------------

SWEEP_VARY = ("alpha0_deg=uniform:5,15", "rider_mass_factor=uniform:0.8,1.2")
SWEEP_CHUNK = 64  # sweep's default --chunk


def _bare_episode(spec: tuple) -> str:
    """Worker: one episode as a bare loop runs it (compiled, no logs, nothing saved); its status."""
    plant_name, model_path, controller, scenario_name, duration_s, overrides, divisor = spec
    from wipmj.studies import validate

    sc = validate.load_scenario(scenario_name)
    sc = scenario.replace_duration(sc, duration_s) if duration_s else sc
    plant, ctrl = assembly.build(plant_name, model_path, controller, sc, dict(overrides), divisor)
    return run_episode(plant, ctrl, sc).status


def _bare_sweep_chunk(params: list[dict]) -> int:
    """Worker: one chunk of sweep variants through the batched runner, as sweep's workers run it,
    with nothing written; the number of episodes."""
    sc = scenario.load("paper")
    return len(batch.run_batch(sc, "backstepping", [batch.Variant(**v) for v in params], nthread=1))


def bare(study: str, jobs: int, n_sweep: int, duration_s: float | None) -> None:
    """The episodes of a study ("validate": --suite default, "claims", "sweep") run bare on a pool of
    `jobs` workers: what bench.studies times against the command (python -m wipmj.studies.bench)."""
    from wipmj.studies import claims, sweep, validate, workers

    if study == "validate":
        items = [(p, validate.case_model(s, None), c, s, duration_s, (), 1) for s, c in validate.plan("default", None)
                 for p in validate.case_plants(validate.load_scenario(s))]  # fmt: skip
        work = _bare_episode
    elif study == "claims":
        tasks = sorted(claims.plan(duration_s, 3 * duration_s if duration_s else None), key=lambda t: -t.duration_s)
        items = [(t.plant, None, claims.CONTROLLER, t.scenario, t.duration_s, t.overrides, t.divisor) for t in tasks]
        work = _bare_episode
    else:
        design = sweep.design(dict(sweep.parse_spec(v) for v in SWEEP_VARY), n_sweep, 0)
        items = [design[i : i + SWEEP_CHUNK] for i in range(0, len(design), SWEEP_CHUNK)]
        work = _bare_sweep_chunk
    with workers.pool(workers.cap(jobs, len(items))) as pool:
        list(pool.map(work, items))


def _timed(argv: list[str]) -> float:
    """Wall seconds of a fresh Python process running argv (its output discarded); it must end with
    exit 0 or 1 (a check failed: the default suite has two findings that fail by design)."""
    import subprocess
    import sys

    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, *argv], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if r.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(argv)} ended with exit {r.returncode}: {r.stderr.strip()[-500:]}")
    return time.perf_counter() - t0


def studies(repeats: int = 3, jobs: int = 2, n_sweep: int = 200, duration_s: float | None = None) -> dict:
    """`wipmj validate --suite default`, `wipmj validate --suite claims` and a n_sweep-episode `wipmj
    sweep`, each end to end (a fresh process: start, imports, episodes, logs, figures, reports) against
    the same episodes run bare in a fresh process on a pool of as many workers (bare()), side by side,
    interleaved; duration_s shortens every episode (a quick check of this code: the figures quoted
    are at the suites' own durations)."""
    cut = ["--duration", f"{duration_s:g}"] if duration_s else []
    vary = [a for v in SWEEP_VARY for a in ("--vary", v)]
    times: dict[str, list[float]] = {k: [] for k in ("validate", "validate_bare", "claims", "claims_bare", "sweep",
                                                     "sweep_bare")}  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        commands = {
            "validate": ["validate", "--suite", "default", *cut, "--out", f"{tmp}/v"],
            "claims": ["validate", "--suite", "claims", *cut, "--out", f"{tmp}/c"],
            "sweep": ["sweep", "paper", "--n", str(n_sweep), *vary, "--out", f"{tmp}/s"],
        }
        for _ in range(repeats):
            for study, argv in commands.items():
                ran = ["-m", "wipmj", *argv, "--jobs", str(jobs), "--force", "--quiet"]
                times[study].append(_timed(ran))
                times[f"{study}_bare"].append(_timed(["-m", "wipmj.studies.bench", study, str(jobs), str(n_sweep),
                                                      str(duration_s or 0)]))  # fmt: skip

    def ratios(study):  # each repeat's own ratio (its two runs are seconds apart)
        return [a / b for a, b in zip(times[study], times[f"{study}_bare"])]

    return {
        "validate_vs_bare": statistics.median(ratios("validate")),
        "claims_vs_bare": statistics.median(ratios("claims")),
        "sweep_vs_bare": statistics.median(ratios("sweep")),
        "study_ratios_by_repeat": {study: ratios(study) for study in commands},
        "study_seconds": {k: statistics.median(v) for k, v in times.items()},
        "study_settings": {
            "repeats": repeats,
            "jobs": jobs,
            "n_sweep": n_sweep,
            "sweep_vary": list(SWEEP_VARY),
            "episode_s": duration_s or "the suites' own",
        },  # fmt: skip
    }


def run(repeats: int = 3, seconds: float = 20.0, n_batch: int = 32, nthread: int = 2) -> dict:
    """All throughput figures and their ratios (JSON-ready)."""
    mj = model.load_model()
    keys = ("raw", "closed", "replay", "python", "logged", "logged100", "analytic", "batch1", "batch", "batch_replay1",
            "batch_replay", "vector_env", "plugin_compiled", "plugin_python")  # fmt: skip
    runs: dict[str, list[float]] = {k: [] for k in keys}
    plugins = EXAMPLES.is_dir()
    _episode("mujoco", 0.1)  # load the compiled engine before timing anything
    _episode("full", 0.1)
    if plugins:
        _episode("mujoco", 0.1, controller=PLUGIN_COMPILED)  # and compile the plugin's law
    batch_s = 10.0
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
            runs["batch1"].append(_batch(n_batch, batch_s, 1))
            runs["batch"].append(_batch(n_batch, batch_s, nthread))
            runs["batch_replay1"].append(_batch(n_batch, batch_s, 1, replay=True))
            runs["batch_replay"].append(_batch(n_batch, batch_s, nthread, replay=True))
            runs["vector_env"].append(_vector_env(threads=nthread))
            if plugins:
                runs["plugin_compiled"].append(_episode("mujoco", seconds, controller=PLUGIN_COMPILED)[0])
                runs["plugin_python"].append(_episode("mujoco", seconds, controller=PLUGIN_PYTHON)[0])
    med = {k: statistics.median(v) for k, v in runs.items() if v}

    def ratio(a, b, scale=1.0):
        """The median over the repeats of a / b: each repeat's two figures are measured seconds apart,
        and the shared host's speed drifts more than that between repeats."""
        return statistics.median(scale * x / y for x, y in zip(runs[a], runs[b]))

    def vs_builtin(key):  # null outside a source tree (no plugin episodes)
        return ratio(key, "closed") if key in med else None

    return {
        "raw_steps_per_s": med["raw"],
        "closed_loop_steps_per_s": med["closed"],
        "replay_steps_per_s": med["replay"],
        "python_closed_loop_steps_per_s": med["python"],
        "logged_steps_per_s": med["logged"],
        "logged_100hz_steps_per_s": med["logged100"],
        "analytic_steps_per_s": med["analytic"],
        "batch_1thread_steps_per_s": med["batch1"],
        "batch_closed_loop_steps_per_s": med["batch"],
        "batch_replay_1thread_steps_per_s": med["batch_replay1"],
        "batch_replay_steps_per_s": med["batch_replay"],
        # Gymnasium vector env (8 robots, 2 threads): env steps/s; each is 10 physics steps (100 Hz actions).
        "vector_env_steps_per_s": med["vector_env"],
        "vector_env_physics_vs_raw": ratio("vector_env", "raw", 10),
        # The compiled closed loop against the physics work alone (the same torques replayed open loop).
        "closed_loop_vs_replay": ratio("closed", "replay"),
        "python_closed_loop_ratio": ratio("python", "replay"),
        "analytic_vs_mujoco": ratio("analytic", "closed"),
        "batch_scaling": ratio("batch", "batch1"),
        # The same for the physics work alone (the torques replayed open loop, no Python at all): what
        # this host's cores give nthread threads, the ceiling of batch_scaling.
        "batch_replay_scaling": ratio("batch_replay", "batch_replay1"),
        "batch_vs_replay": ratio("batch", "batch_replay"),
        "closed_loop_ratio": ratio("closed", "raw"),
        # Logging's cost: full-rate and 100 Hz MCAP logging against the same run unlogged, same engine.
        "logged_vs_unlogged": ratio("logged", "closed"),
        "logged_100hz_vs_unlogged": ratio("logged100", "closed"),
        "logged_ratio": ratio("logged", "raw"),
        "logged_100hz_ratio": ratio("logged100", "raw"),
        # A user's controller against the built-in paper law, both compiled (the plugin: a LawController,
        # examples/pd_compiled.py), and a plain protocol plugin asked as Python each tick (examples/pd_balancer.py).
        # null outside a source tree (no examples/).
        "plugin_compiled_steps_per_s": med.get("plugin_compiled"),
        "plugin_python_steps_per_s": med.get("plugin_python"),
        "plugin_compiled_vs_builtin": vs_builtin("plugin_compiled"),
        "plugin_python_vs_builtin": vs_builtin("plugin_python"),
        "settings": {
            "repeats": repeats,
            "episode_s": seconds,
            "n_batch": n_batch,
            "nthread": nthread,
            "batch_episode_s": batch_s,
            "controller": "backstepping",
            "scenario": "paper",
            "engine": "compiled (wipmj.loop.engine) unless named python",
        },
    }


if __name__ == "__main__":  # bench.studies' bare side: python -m wipmj.studies.bench STUDY JOBS N_SWEEP DURATION_S
    import sys

    name, n_jobs, n, cut_s = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
    bare(name, n_jobs, n, cut_s or None)
