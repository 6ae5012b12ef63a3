"""``wipmj sweep``: Monte-Carlo or grid sweeps of batched MuJoCo episodes on any executor.

Episodes run in chunks through batch.run_batch; a chunk is one task for a
concurrent.futures-style executor (a local process pool, or a Dask cluster's
``client.get_executor()``), so the same command scales from 2 cores to a cluster.
Only per-episode summaries are kept; they are appended to episodes.csv as chunks
finish, so an interrupted sweep keeps every finished chunk and ``--resume`` skips them.
"""

from __future__ import annotations

import concurrent.futures
import csv
import io
import itertools
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import scipy.stats

from wipmj.loop import batch
from wipmj.output import check_replaceable, save_figure, writing
from wipmj.progress import bar as progress_bar
from wipmj.studies import workers

COLUMNS = [
    "index",
    "chunk",
    *batch.VARIABLES,
    "status",
    "converged",
    "t_converge_s",
    "max_abs_tilt_deg",
    "rms_tilt_deg_after_10s",
    "peak_wheel_torque_nm",
    "saturation_fraction",
    "final_speed_m_s",
    "randomised",  # the scenario's [randomise] values of the episode, "name=value;..." ("" without)
]


class SweepError(ValueError):
    """A sweep specification that cannot be used."""


# Values a variable accepts: (smallest, description); factors and gains must be positive.
MINIMUM = {
    "rider_mass_factor": (0.0, "> 0"),
    "com_height_factor": (0.0, "> 0"),
    "friction": (0.0, "> 0"),
    "gain_scale": (0.0, "> 0"),
    "initial_fraction": (0.0, ">= 0 (0: estimates start at zero)"),
}


def parse_spec(text: str) -> tuple[str, tuple]:
    """KEY=SPEC -> (key, spec); SPEC is uniform:LO,HI | grid:LO,HI,K | choice:A,B,... | a number."""
    if "=" not in text:
        raise SweepError(f"--vary {text!r}: expected KEY=SPEC, e.g. alpha0_deg=uniform:0,30")
    key, spec = text.split("=", 1)
    if key not in batch.VARIABLES:
        raise SweepError(f"--vary {text!r}: unknown variable {key!r}; available: {', '.join(batch.VARIABLES)}")
    kind, _, args = spec.partition(":")
    try:
        if not args:
            kind, args = "fixed", spec
        nums = [float(a) for a in args.split(",")]
    except ValueError:
        raise SweepError(
            f"--vary {text!r}: expected numbers in uniform:LO,HI, grid:LO,HI,K, choice:A,B or a number"
        ) from None
    if not all(math.isfinite(x) for x in nums):
        raise SweepError(f"--vary {text!r}: values must be finite")
    lowest, accepted = MINIMUM.get(key, (-math.inf, "any number"))
    bounds = nums[:2] if kind == "grid" else nums
    if any(x < lowest or (x == lowest and key != "initial_fraction") for x in bounds):
        raise SweepError(f"--vary {text!r}: {key} must be {accepted}")
    if kind == "fixed" and len(nums) == 1:
        return key, ("fixed", nums[0])
    if kind == "uniform" and len(nums) == 2 and nums[0] <= nums[1]:
        return key, ("uniform", nums[0], nums[1])
    if kind == "grid" and len(nums) == 3 and nums[0] <= nums[1] and nums[2] >= 1 and nums[2] == int(nums[2]):
        return key, ("grid", nums[0], nums[1], int(nums[2]))
    if kind == "choice" and nums:
        return key, ("choice", *nums)
    raise SweepError(f"--vary {text!r}: expected uniform:LO,HI (LO <= HI), grid:LO,HI,K (K >= 1) or choice:A,B,...")


def design(specs: dict[str, tuple], n: int | None, seed: int) -> list[dict]:
    """Episode parameters: the grid product, or n random draws (seeded); fixed values apply to all."""
    grids = {k: s for k, s in specs.items() if s[0] == "grid"}
    random = {k: s for k, s in specs.items() if s[0] in ("uniform", "choice")}
    if grids and random:
        raise SweepError(
            "mix of grid and random specs: use either grid:... for every swept variable, or uniform/choice with --n"
        )
    fixed = {k: s[1] for k, s in specs.items() if s[0] == "fixed"}
    if grids:
        axes = [np.linspace(s[1], s[2], s[3]) for s in grids.values()]
        return [{**fixed, **dict(zip(grids, map(float, point)))} for point in itertools.product(*axes)]
    if n is None or n < 1:
        raise SweepError("--n N (>= 1) is needed for uniform or choice specs")
    rng = np.random.default_rng(seed)
    draws = {}
    for k, s in random.items():
        draws[k] = rng.uniform(s[1], s[2], n) if s[0] == "uniform" else rng.choice(np.array(s[1:]), n)
    return [{**fixed, **{k: float(v[i]) for k, v in draws.items()}} for i in range(n)]


def run_chunk(task: dict) -> dict:
    """Worker: one chunk of episodes through the batched runner."""
    from wipmj import scenario

    sc = scenario.parse(task["scenario_text"], task["scenario_name"])
    variants = [batch.Variant(**p) for p in task["params"]]
    summaries = batch.run_batch(sc, task["controller"], variants, task["model"], nthread=1, episodes=task["indices"])
    return {"chunk": task["chunk"], "indices": task["indices"], "params": task["params"], "summaries": summaries}


MAX_RETRIES = 3  # fresh pools after a worker died, before the sweep gives up (finished chunks are kept)


def _ask_identity(address: str, timeout: float) -> None:
    """TimeoutError unless a Dask scheduler at address answers its identity request within timeout
    (a listener that accepts and stays silent would hold Client(...) forever)."""
    import asyncio

    from distributed.comm import connect

    async def ask():
        comm = await connect(address, timeout=timeout)
        try:
            await comm.write({"op": "identity", "reply": True})
            await comm.read()
        finally:
            comm.abort()

    asyncio.run(asyncio.wait_for(ask(), timeout))


def make_executor(spec: str, jobs: int):
    """'local' -> a process pool of `jobs`; 'dask://HOST:PORT' -> that cluster's executor."""
    if spec == "local":
        return workers.executor(jobs), None
    if spec.startswith("dask://"):
        try:
            from distributed import Client
        except ImportError:
            raise SweepError(
                "--executor dask://... needs the 'distributed' package: pip install 'wipmj[dist]'"
            ) from None
        host, _, port = spec[len("dask://") :].rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise SweepError(f"--executor {spec!r}: expected dask://HOST:PORT with a port 1-65535")
        raw = os.environ.get("WIPMJ_DASK_TIMEOUT_S", "10")  # seconds to reach the scheduler
        try:
            timeout = float(raw)
        except ValueError:
            timeout = math.nan
        if not 0 < timeout <= 3600:
            raise SweepError(f"WIPMJ_DASK_TIMEOUT_S = {raw!r}: expected seconds, > 0 and <= 3600")
        address = "tcp://" + spec[len("dask://") :]
        try:
            _ask_identity(address, timeout)  # Client's own timeout covers the connect, not the answer
            client = Client(address, timeout=timeout)
        except TimeoutError:  # (an OSError: before it)
            raise SweepError(
                f"cannot reach the Dask scheduler at {spec}: no answer within {timeout:g} s "
                "(something listens there but is no scheduler; WIPMJ_DASK_TIMEOUT_S sets the wait)"
            ) from None
        except (OSError, ValueError) as exc:
            raise SweepError(f"cannot reach the Dask scheduler at {spec}: {exc}") from None
        return client.get_executor(), client
    raise SweepError(f"--executor {spec!r}: expected 'local' or 'dask://HOST:PORT'")


def wilson(successes: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate (scipy.stats.binomtest; (0, 1) with no episodes)."""
    if n == 0:
        return (0.0, 1.0)
    ci = scipy.stats.binomtest(successes, n).proportion_ci(confidence_level=0.95, method="wilson")
    return (float(ci.low), float(ci.high))


def clean(v):
    """A float as written to the CSV: rounded to 12 significant digits, so csv writes the shortest text
    that reads back as that (1.898, not 1.8980000000000001). The noise it drops is floating-point error
    of how a value was computed (a time on the step grid as k * dt = 1898 * 0.001, a grid point from
    linspace), in the last 3-4 of a double's ~16 digits; nothing this simulator measures resolves 1e-12
    relative. Other values pass unchanged."""
    if isinstance(v, float) and math.isfinite(v):
        return float(f"{v:.12g}")
    return v


def _rows(result: dict) -> list[dict]:
    rows = []
    for i, p, s in zip(result["indices"], result["params"], result["summaries"]):
        full = {**{k: "" for k in batch.VARIABLES}, **p}
        row = {
            "index": i,
            "chunk": result["chunk"],
            **full,
            **{k: s.get(k) for k in COLUMNS[2 + len(batch.VARIABLES) : -1]},
            "randomised": ";".join(f"{k}={clean(float(v))!r}" for k, v in (s.get("randomised") or {}).items()),
        }
        rows.append({k: clean(v) for k, v in row.items()})
    return rows


def read_done(csv_path: Path) -> dict[int, dict]:
    """Episodes already in episodes.csv (for --resume); a last row cut short (a kill, a full disk
    mid-write) is not one of them."""
    if not csv_path.exists():
        return {}
    with open(csv_path, newline="") as f:
        text = f.read()
    complete = text[: text.rfind("\n") + 1]  # rows end with a newline: what follows the last one is cut
    return {int(r["index"]): r for r in csv.DictReader(io.StringIO(complete))}


def _drop_cut_row(csv_path: Path) -> None:
    """Truncate episodes.csv after its last complete row, so appended rows start on a line of their own."""
    with open(csv_path, "rb+") as f:
        data = f.read()
        f.truncate(data.rfind(b"\n") + 1)


def run_sweep(
    scenario_name: str,
    scenario_text: str,
    controller: str,
    params: list[dict],
    out: Path,
    model: str | None,
    executor_spec: str = "local",
    jobs: int = 2,
    chunk: int = 64,
    resume: bool = False,
    progress=sys.stderr,
) -> dict:
    """Run (or resume) the sweep; rows are appended to out/episodes.csv as chunks finish."""
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "episodes.csv"
    done = read_done(csv_path) if resume else {}
    todo = [i for i in range(len(params)) if i not in done]
    first_chunk = 1 + max((int(r["chunk"]) for r in done.values()), default=-1)
    tasks = [
        {
            "chunk": first_chunk + c,
            "indices": todo[c * chunk : (c + 1) * chunk],
            "params": [params[i] for i in todo[c * chunk : (c + 1) * chunk]],
            "scenario_text": scenario_text,
            "scenario_name": scenario_name,
            "controller": controller,
            "model": model,
        }
        for c in range(math.ceil(len(todo) / chunk))
    ]
    new_file = not csv_path.exists() or not resume
    check_replaceable(csv_path)
    if not new_file:
        with writing(csv_path):
            _drop_cut_row(csv_path)
    start = time.time()
    executor, client = make_executor(executor_spec, workers.cap(jobs, len(tasks)))
    shown = progress_bar(len(todo), f"sweep {scenario_name}", enabled=progress is not None and progress is not False)
    try:
        with shown, writing(csv_path), open(csv_path, "w" if new_file else "a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            if new_file:
                writer.writeheader()
            pending, attempt = list(tasks), 0
            while pending:
                futures = {executor.submit(run_chunk, t): t for t in pending}
                lost = []
                for fut in workers.completed(futures):
                    try:
                        result = fut.result()
                    except concurrent.futures.process.BrokenProcessPool:
                        lost.append(futures[fut])  # its worker died (OOM killer, kill): run it again
                        continue
                    rows = _rows(result)
                    writer.writerows(rows)
                    f.flush()
                    os.fsync(f.fileno())
                    shown.update(len(rows))
                pending = sorted(lost, key=lambda t: t["chunk"])
                if pending:
                    attempt += 1
                    if attempt > MAX_RETRIES:
                        raise SweepError(
                            f"a worker died {attempt} times; {len(pending)} chunks unfinished "
                            f"(finished episodes are in {csv_path}: --resume continues)"
                        )
                    print(
                        f"wipmj sweep: a worker process died; running {len(pending)} unfinished chunks again on a "
                        f"fresh pool (retry {attempt}/{MAX_RETRIES})",
                        file=sys.stderr,
                    )
                    executor.shutdown(wait=False, cancel_futures=True)
                    executor, client = make_executor(executor_spec, workers.cap(jobs, len(pending)))
    except BaseException:
        if client is None:
            workers.stop(executor)  # interrupted: finished chunks are on disk, running ones are dropped now
        raise
    finally:
        executor.shutdown(wait=True, cancel_futures=True) if client is None else client.close()
    return summarize(csv_path, time.time() - start, len(done))


def summarize(csv_path: Path, elapsed_s: float, resumed: int) -> dict:
    """Success rate (converged) with its Wilson interval, status counts, from episodes.csv."""
    rows = list(read_done(csv_path).values())
    n = len(rows)
    ok = sum(r["converged"] == "True" for r in rows)
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    lo, hi = wilson(ok, n)
    return {
        "n_episodes": n,
        "n_converged": ok,
        "success_rate": ok / n if n else float("nan"),
        "success_rate_ci95": [lo, hi],
        "status_counts": statuses,
        "elapsed_s": elapsed_s,
        "resumed_from": resumed,
    }


def robustness_map(csv_path: Path, varied: list[str], path: Path) -> None:
    """Success (and settling time) over the first two swept variables; one variable: binned success rate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(read_done(csv_path).values())
    conv = np.array([r["converged"] == "True" for r in rows])
    t_c = np.array([float(r["t_converge_s"]) if r["t_converge_s"] not in ("", "None") else np.nan for r in rows])
    fig, ax = plt.subplots(figsize=(7, 5))
    if len(varied) >= 2:
        x = np.array([float(r[varied[0]]) for r in rows])
        y = np.array([float(r[varied[1]]) for r in rows])
        sc = ax.scatter(x[conv], y[conv], c=t_c[conv], cmap="viridis", s=18, label="converged (colour: t_converge)")
        ax.scatter(x[~conv], y[~conv], marker="x", color="red", s=22, label="not converged / fell")
        fig.colorbar(sc, ax=ax, label="time to converge [s]")
        ax.set_xlabel(f"{varied[0]} ({batch.VARIABLES[varied[0]]})")
        ax.set_ylabel(f"{varied[1]} ({batch.VARIABLES[varied[1]]})")
        ax.legend(fontsize=8, loc="best")
    elif varied:
        x = np.array([float(r[varied[0]]) for r in rows])
        edges = np.linspace(x.min(), x.max(), min(20, max(2, len(x) // 10)) + 1)
        which = np.clip(np.digitize(x, edges) - 1, 0, len(edges) - 2)
        rate = [conv[which == i].mean() if np.any(which == i) else np.nan for i in range(len(edges) - 1)]
        ax.step(edges[:-1], rate, where="post")
        ax.set_xlabel(f"{varied[0]} ({batch.VARIABLES[varied[0]]})")
        ax.set_ylabel("success rate")
        ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    ax.set_title("robustness map (success: converged by 5 s and stays)")
    fig.tight_layout()
    save_figure(fig, path, 90)
    plt.close(fig)


def worst(csv_path: Path, k: int) -> list[dict]:
    """The k episodes with the largest peak tilt (fallen ones first)."""
    rows = list(read_done(csv_path).values())
    rows.sort(key=lambda r: (r["status"] == "ok", -float(r["max_abs_tilt_deg"] or 0)))
    return rows[:k]


def write_summary(path: Path, data: dict) -> None:
    """Atomic JSON write, non-finite floats as null (the CLI's writer)."""
    from wipmj.output import write_json

    write_json(path, data)
