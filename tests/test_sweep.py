"""Sweeps: specs, seeded designs, end to end, resume, and a real local Dask cluster."""

import csv
import io
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

from wipmj.cli import main
from wipmj.loop import batch
from wipmj.studies import sweep

SHORT = (
    'name = "short"\nduration_s = 3.0\n[initial]\ntheta_rad = -0.1\nalpha_deg = 10.0\nv_m_s = 0.08\n'
    "[reference]\ntheta_rate_rad_s = 0.4\n"
)


def strip(table):
    """Rows without the chunk number (chunks are renumbered on resume and per executor)."""
    return [{k: v for k, v in r.items() if k != "chunk"} for r in table]


def rows(path):
    with open(path, newline="") as f:
        return sorted(csv.DictReader(f), key=lambda r: int(r["index"]))


def test_specs_and_designs():
    assert sweep.parse_spec("alpha0_deg=uniform:0,30") == ("alpha0_deg", ("uniform", 0.0, 30.0))
    assert sweep.parse_spec("friction=grid:0.3,1,3") == ("friction", ("grid", 0.3, 1.0, 3))
    assert sweep.parse_spec("gain_scale=1.5") == ("gain_scale", ("fixed", 1.5))
    for bad in [
        "alpha0_deg",
        "speed=uniform:0,1",
        "alpha0_deg=uniform:3,1",
        "friction=grid:0,1,0",
        "alpha0_deg=uniform:a,b",
        "alpha0_deg=nan",
    ]:
        with pytest.raises(sweep.SweepError):
            sweep.parse_spec(bad)
    # Out of the physical range: factors and gain scales must be > 0, estimate fractions >= 0.
    for bad, accepted in [
        ("gain_scale=0", "> 0"),
        ("gain_scale=grid:-1,2,3", "> 0"),
        ("rider_mass_factor=uniform:0,2", "> 0"),
        ("friction=-0.5", "> 0"),
        ("initial_fraction=choice:0.5,-1", ">= 0"),
    ]:
        with pytest.raises(sweep.SweepError, match=accepted):
            sweep.parse_spec(bad)
    assert sweep.parse_spec("initial_fraction=0") == ("initial_fraction", ("fixed", 0.0))
    specs = dict([sweep.parse_spec("alpha0_deg=uniform:0,30"), sweep.parse_spec("gain_scale=1.2")])
    assert sweep.design(specs, 5, seed=1) == sweep.design(specs, 5, seed=1)
    assert sweep.design(specs, 5, seed=1) != sweep.design(specs, 5, seed=2)
    assert all(d["gain_scale"] == 1.2 for d in sweep.design(specs, 5, 0))
    grid = dict([sweep.parse_spec("friction=grid:0.3,1,3"), sweep.parse_spec("alpha0_deg=grid:0,20,2")])
    assert len(sweep.design(grid, None, 0)) == 6
    # Newcombe (1998), Statistics in Medicine 17:857, Table I, method 3 (Wilson score), to the 4 digits printed.
    for (k, n), (lo, hi) in {
        (81, 263): (0.2553, 0.3662),
        (15, 148): (0.0624, 0.1605),
        (0, 20): (0.0000, 0.1611),
        (1, 29): (0.0061, 0.1718),
    }.items():
        assert sweep.wilson(k, n) == pytest.approx((lo, hi), abs=5e-5)
    assert sweep.wilson(0, 0) == (0.0, 1.0)


def test_sweep_end_to_end(tmp_path, capsys):
    sc = tmp_path / "short.toml"
    sc.write_text(SHORT)
    out = tmp_path / "out"
    args = [
        "sweep",
        str(sc),
        "--n",
        "12",
        "--vary",
        "alpha0_deg=uniform:0,35",
        "--vary",
        "rider_mass_factor=uniform:0.5,1.5",
        "--chunk",
        "4",
        "--jobs",
        "2",
        "--worst",
        "1",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    assert "success (converged by 5 s)" in capsys.readouterr().out
    table = rows(out / "episodes.csv")
    assert [int(r["index"]) for r in table] == list(range(12))
    assert sorted({int(r["chunk"]) for r in table}) == [0, 1, 2]  # 12 episodes in chunks of 4, numbered from 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_episodes"] == 12
    ok = sum(r["converged"] == "True" for r in table)
    assert summary["success_rate"] == ok / 12  # the success rate is the share of converged episodes
    assert summary["success_rate_ci95"] == list(sweep.wilson(ok, 12))
    assert (out / "robustness.png").stat().st_size > 5000
    traces = sorted((out / "worst").glob("*.mcap"))
    assert len(summary["worst_traces"]) == 1 and len(traces) == 1 and traces[0].stat().st_size > 1000
    assert main(args) == 2  # an earlier sweep is not overwritten


def test_resume_redoes_nothing_finished(tmp_path):
    sc = tmp_path / "short.toml"
    sc.write_text(SHORT)
    base = [
        "sweep",
        str(sc),
        "--n",
        "8",
        "--vary",
        "alpha0_deg=uniform:0,20",
        "--chunk",
        "2",
        "--jobs",
        "2",
        "--worst",
        "0",
    ]
    assert main([*base, "--out", str(tmp_path / "full")]) == 0
    part = tmp_path / "part"
    assert main([*base, "--out", str(part)]) == 0
    # As if killed after chunks 0 and 2 finished, whichever order the chunks finished in.
    header, *lines = (part / "episodes.csv").read_text().splitlines()
    index = header.split(",").index("index")
    kept = [line for line in lines if int(line.split(",")[index]) in {0, 1, 4, 5}]
    (part / "episodes.csv").write_text("\n".join([header, *kept]) + "\n")
    assert main([*base, "--out", str(part), "--resume"]) == 0
    assert json.loads((part / "summary.json").read_text())["resumed_from"] == 4
    assert strip(rows(part / "episodes.csv")) == strip(rows(tmp_path / "full" / "episodes.csv"))
    chunks = {int(r["index"]): r["chunk"] for r in rows(part / "episodes.csv")}
    assert {chunks[i] for i in (0, 1, 4, 5)} == {"0", "2"}  # kept as they were
    assert {chunks[i] for i in (2, 3, 6, 7)} == {"3", "4"}  # redone: exactly the missing ones, numbered on
    assert main([*base[:3], "9", *base[4:], "--out", str(part), "--resume"]) == 2  # another design


def test_dask_cluster_through_the_cli_gives_the_local_results(tmp_path):
    distributed = pytest.importorskip("distributed")
    sc = tmp_path / "short.toml"
    sc.write_text(SHORT)
    base = ["sweep", str(sc), "--n", "6", "--vary", "alpha0_deg=uniform:0,25", "--chunk", "3", "--worst", "0"]
    assert main([*base, "--jobs", "2", "--out", str(tmp_path / "local"), "--quiet"]) == 0
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        address = cluster.scheduler_address.replace("tcp://", "")
        assert main([*base, "--executor", f"dask://{address}", "--out", str(tmp_path / "dask"), "--quiet"]) == 0
    assert len(rows(tmp_path / "dask" / "episodes.csv")) == 6
    assert strip(rows(tmp_path / "dask" / "episodes.csv")) == strip(rows(tmp_path / "local" / "episodes.csv"))


def test_a_silent_listener_as_dask_scheduler_is_one_line_not_a_hang(tmp_path, monkeypatch, capsys):
    # It accepts the connection and never answers: Client(timeout=...) waited past 70 s for the
    # scheduler's answer (the timeout covers the connect only); now the wait is WIPMJ_DASK_TIMEOUT_S.
    import socket
    import threading

    pytest.importorskip("distributed")
    server, held = socket.create_server(("127.0.0.1", 0)), []
    threading.Thread(target=lambda: [held.append(server.accept()) for _ in iter(int, 1)], daemon=True).start()
    monkeypatch.setenv("WIPMJ_DASK_TIMEOUT_S", "1")
    args = ["sweep", "paper", "--n", "2", "--vary", "alpha0_deg=uniform:0,20", "--out", str(tmp_path / "d")]
    assert main([*args, "--executor", f"dask://127.0.0.1:{server.getsockname()[1]}", "--quiet"]) == 2
    server.close()
    err = capsys.readouterr().err.strip()
    assert "no answer within 1 s" in err and "\n" not in err, err


def test_an_unreachable_dask_scheduler_is_one_line_and_exit_2(tmp_path, monkeypatch, capsys):
    pytest.importorskip("distributed")
    monkeypatch.setenv("WIPMJ_DASK_TIMEOUT_S", "1")
    args = ["sweep", "paper", "--n", "2", "--vary", "alpha0_deg=uniform:0,20", "--out", str(tmp_path / "d")]
    assert main([*args, "--executor", "dask://127.0.0.1:9", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err.startswith("wipmj sweep: error: cannot reach the Dask scheduler at dask://127.0.0.1:9") and "\n" not in err
    )


def _dies_once(task):
    """run_chunk, but the worker process running chunk 1 dies the first time (as under the OOM killer)."""
    import os

    marker = Path(os.environ["WIPMJ_TEST_MARKER"])
    if task["chunk"] == 1 and not marker.exists():
        marker.write_text("died")
        os._exit(9)
    return _real_run_chunk(task)


_real_run_chunk = sweep.run_chunk


def test_a_lost_worker_is_survived_and_every_episode_is_written_once(tmp_path, monkeypatch, capsys):
    params = sweep.design(dict([sweep.parse_spec("alpha0_deg=uniform:0,25")]), 6, seed=3)
    undisturbed = sweep.run_sweep(
        "short", SHORT, "backstepping", params, tmp_path / "a", None, "local", 2, 2, progress=None
    )
    monkeypatch.setenv("WIPMJ_TEST_MARKER", str(tmp_path / "died"))
    monkeypatch.setattr(sweep, "run_chunk", _dies_once)  # the pool forks: workers see the patched function
    disturbed = sweep.run_sweep(
        "short", SHORT, "backstepping", params, tmp_path / "b", None, "local", 2, 2, progress=None
    )
    assert (tmp_path / "died").exists()  # a worker really died
    assert "a worker process died; running" in capsys.readouterr().err
    rows = {}
    for name in ("a", "b"):
        with open(tmp_path / name / "episodes.csv") as f:
            rows[name] = sorted((r["index"], r["t_converge_s"], r["max_abs_tilt_deg"]) for r in csv.DictReader(f))
    assert [r[0] for r in rows["b"]] == [str(i) for i in range(6)]  # every episode exactly once
    assert rows["a"] == rows["b"] and disturbed["success_rate"] == undisturbed["success_rate"]


def test_a_full_disk_mid_row_is_one_line_and_resume_completes_the_csv(tmp_path, monkeypatch, capsys):
    # The CSV's file fails with ENOSPC in the middle of a row (10 bytes into the fifth), as a full
    # disk does; the rows before it stay, the cut row is dropped, --resume finishes the sweep.
    import builtins
    import errno

    sc = tmp_path / "short.toml"
    sc.write_text(SHORT)
    base = ["sweep", str(sc), "--n", "8", "--vary", "alpha0_deg=uniform:0,20", "--chunk", "2", "--jobs", "1"]
    base += ["--worst", "0"]
    assert main([*base, "--out", str(tmp_path / "full")]) == 0
    header_and_4_rows = (tmp_path / "full" / "episodes.csv").read_bytes().split(b"\n")[:5]
    cut = sum(len(line) + 1 for line in header_and_4_rows) + 10
    real_open = builtins.open

    class Filling:
        def __init__(self, f):
            self.f, self.written = f, 0

        def write(self, s):
            if self.written + len(s) > cut:
                self.f.write(s[: cut - self.written])  # what fits reaches the disk
                self.f.flush()
                raise OSError(errno.ENOSPC, "No space left on device")
            self.written += len(s)
            return self.f.write(s)

        def __getattr__(self, name):
            return getattr(self.f, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    def full_disk_open(path, mode="r", *args, **kwargs):
        f = real_open(path, mode, *args, **kwargs)
        return Filling(f) if str(path).endswith("episodes.csv") and "w" in mode else f

    monkeypatch.setattr(sweep, "open", full_disk_open, raising=False)
    part = tmp_path / "part"
    assert main([*base, "--out", str(part)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"wipmj sweep: error: cannot write {part / 'episodes.csv'}: No space left on device (errno 28)"
    data = (part / "episodes.csv").read_bytes()
    assert len(data) == cut and not data.endswith(b"\n")  # cut in the middle of a row
    kept = len(sweep.read_done(part / "episodes.csv"))
    assert 0 < kept < 8
    monkeypatch.undo()
    assert main([*base, "--out", str(part), "--resume"]) == 0
    assert strip(rows(part / "episodes.csv")) == strip(rows(tmp_path / "full" / "episodes.csv"))
    kept, added = rows(part / "episodes.csv")[:4], rows(part / "episodes.csv")[4:]
    assert {r["chunk"] for r in kept} == {"0", "1"} and {r["chunk"] for r in added} == {"2", "3"}  # numbered on


def test_designs_by_hand():
    grid = dict([sweep.parse_spec("friction=grid:0.5,1.5,3"), sweep.parse_spec("gain_scale=2")])
    assert sweep.design(grid, None, 0) == [
        {"gain_scale": 2.0, "friction": 0.5},
        {"gain_scale": 2.0, "friction": 1.0},
        {"gain_scale": 2.0, "friction": 1.5},
    ]
    two = dict([sweep.parse_spec("friction=grid:0.5,1,2"), sweep.parse_spec("alpha0_deg=grid:0,10,2")])
    assert sweep.design(two, None, 0) == [
        {"friction": f, "alpha0_deg": a} for f in (0.5, 1.0) for a in (0.0, 10.0)
    ]  # every combination, the first variable slowest
    assert sweep.design(dict([sweep.parse_spec("friction=grid:0.7,0.7,1")]), None, 0) == [{"friction": 0.7}]
    rand = dict([sweep.parse_spec("alpha0_deg=uniform:5,6"), sweep.parse_spec("friction=choice:0.2,0.9")])
    d = sweep.design(rand, 400, seed=4)
    assert len(d) == 400 and all(5 <= e["alpha0_deg"] <= 6 and e["friction"] in (0.2, 0.9) for e in d)
    assert 150 < sum(e["friction"] == 0.2 for e in d) < 250  # both choices drawn, about equally
    assert np.std([e["alpha0_deg"] for e in d]) == pytest.approx(1 / math.sqrt(12), rel=0.1)  # uniform on 1
    with pytest.raises(sweep.SweepError, match="mix of grid and random"):
        sweep.design(dict([sweep.parse_spec("gain_scale=grid:1,2,2"), sweep.parse_spec("friction=choice:1,2")]), 4, 0)
    for n in (None, 0):
        with pytest.raises(sweep.SweepError, match="--n N"):
            sweep.design(rand, n, 0)
    # Boundaries of the specs: LO = HI is a point; K must be a whole number >= 1; a factor of 0 is refused.
    assert sweep.parse_spec("alpha0_deg=uniform:4,4") == ("alpha0_deg", ("uniform", 4.0, 4.0))
    assert sweep.parse_spec("friction=choice:0.3") == ("friction", ("choice", 0.3))
    assert sweep.parse_spec("alpha0_deg=-5") == ("alpha0_deg", ("fixed", -5.0))
    for bad in ("friction=grid:0.3,1,2.5", "friction=grid:0.3,1,0", "friction=grid:1,0.3,2", "friction=0",
                "friction=uniform:0.5", "alpha0_deg=grid:0,1", "friction=choice:0.5,0.7,-1"):  # fmt: skip
        with pytest.raises(sweep.SweepError):
            sweep.parse_spec(bad)


def test_summary_and_worst_of_a_hand_written_csv(tmp_path):
    # 10 episodes, 3 converged; one fell, one diverged; an 11th row cut short by a kill is not counted.
    path = tmp_path / "episodes.csv"
    header = ",".join(sweep.COLUMNS)
    rows = []
    table = [("ok", True, 2.0), ("ok", True, 3.0), ("ok", False, 9.0), ("fell", False, 40.0),
             ("ok", True, 1.0), ("diverged", False, 12.0), ("ok", False, 7.0), ("ok", False, 8.0),
             ("ok", False, 0.5), ("ok", False, "")]  # fmt: skip
    for i, (status, conv, tilt) in enumerate(table):
        row = {c: "" for c in sweep.COLUMNS}
        row.update(index=i, chunk=0, status=status, converged=conv, max_abs_tilt_deg=tilt)
        rows.append(",".join(str(row[c]) for c in sweep.COLUMNS))
    path.write_text(header + "\n" + "\n".join(rows) + "\n10,0,1.0,2")
    s = sweep.summarize(path, 1.5, 2)
    assert (s["n_episodes"], s["n_converged"], s["success_rate"]) == (10, 3, 0.3)
    assert s["status_counts"] == {"ok": 8, "fell": 1, "diverged": 1}
    ci = scipy.stats.binomtest(3, 10).proportion_ci(0.95, method="wilson")
    assert s["success_rate_ci95"] == pytest.approx([ci.low, ci.high]) and (s["elapsed_s"], s["resumed_from"]) == (
        1.5,
        2,
    )
    # 3 of 10 by the Wilson formula itself: (p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n).
    z, p, n = 1.959964, 3 / 10, 10
    mid, half = p + z * z / (2 * n), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    assert s["success_rate_ci95"] == pytest.approx([(mid - half) / (1 + z * z / n), (mid + half) / (1 + z * z / n)])
    # Worst: the fallen ones first (not "ok"), then by the largest peak tilt; no recorded tilt counts as 0.
    assert [int(r["index"]) for r in sweep.worst(path, 4)] == [3, 5, 2, 7]
    assert [int(r["index"]) for r in sweep.worst(path, 10)][-2:] == [8, 9]
    empty = tmp_path / "none.csv"
    empty.write_text(header + "\n")
    e = sweep.summarize(empty, 0.0, 0)
    assert e["n_episodes"] == 0 and math.isnan(e["success_rate"]) and e["success_rate_ci95"] == [0.0, 1.0]


def test_a_result_row_has_each_summary_figure_in_its_column():
    summary = {k: f"v-{k}" for k in sweep.COLUMNS}
    summary["randomised"] = {"mass_factor": 1.25, "imu_delay_s": 0.004}  # [randomise]'s values
    result = {"chunk": 7, "indices": [11], "params": [{"friction": 0.4}], "summaries": [summary]}
    (row,) = sweep._rows(result)
    assert row["index"] == 11 and row["chunk"] == 7 and row["friction"] == 0.4 and list(row) == sweep.COLUMNS
    assert all(row[k] == "" for k in batch.VARIABLES if k != "friction")
    assert all(row[k] == f"v-{k}" for k in sweep.COLUMNS[2 + len(batch.VARIABLES) : -1])
    assert row["randomised"] == "mass_factor=1.25;imu_delay_s=0.004"


def test_csv_numbers_read_cleanly_and_keep_their_precision():
    # A convergence time on the step grid computed as k * dt, and a grid point from linspace: float noise.
    noisy, grid = 1898 * 0.001, float(np.linspace(0, 0.3, 4)[1])
    assert repr(noisy) == "1.8980000000000001" and repr(grid) == "0.09999999999999999"
    summary = {k: None for k in sweep.COLUMNS}
    summary.update(status="ok", converged=True, t_converge_s=noisy, max_abs_tilt_deg=np.float64(12.3456789012),
                   rms_tilt_deg_after_10s=float("nan"), saturation_fraction=1 / 3,
                   randomised={"mass_factor": 0.1 + 0.2})  # fmt: skip
    result = {"chunk": 0, "indices": [0], "params": [{"friction": grid}], "summaries": [summary]}
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=sweep.COLUMNS)
    writer.writeheader()
    writer.writerows(sweep._rows(result))
    (row,) = csv.DictReader(io.StringIO(text.getvalue()))
    assert (row["t_converge_s"], row["friction"], row["randomised"]) == ("1.898", "0.1", "mass_factor=0.3")
    assert row["max_abs_tilt_deg"] == "12.3456789012"  # a measured value's 12 digits, all kept
    assert float(row["saturation_fraction"]) == pytest.approx(1 / 3, rel=1e-12)
    assert (row["rms_tilt_deg_after_10s"], row["converged"], row["final_speed_m_s"]) == ("nan", "True", "")
    for cell in row.values():
        digits = re.fullmatch(r"-?(\d+)\.?(\d*)(?:e[-+]\d+)?", cell)
        assert digits is None or len((digits[1] + digits[2]).lstrip("0")) <= 15, cell


def test_an_unknown_executor_is_refused():
    for spec in ("ray", "locals", "dask:/host"):
        with pytest.raises(sweep.SweepError, match="expected 'local' or 'dask://HOST:PORT'"):
            sweep.make_executor(spec, 2)


def _always_dies(task):
    import os

    if task["chunk"] == 1:
        os._exit(9)
    return _real_run_chunk(task)


def test_a_worker_that_always_dies_is_given_up_after_three_fresh_pools(tmp_path, monkeypatch, capsys):
    params = sweep.design(dict([sweep.parse_spec("alpha0_deg=uniform:0,25")]), 2, seed=3)
    monkeypatch.setattr(sweep, "run_chunk", _always_dies)
    with pytest.raises(sweep.SweepError, match="a worker died 4 times; 1 chunks unfinished"):
        sweep.run_sweep("short", SHORT, "backstepping", params, tmp_path / "d", None, "local", 1, 1, progress=None)
    err = capsys.readouterr().err
    assert [f"(retry {i}/3)" in err for i in (1, 2, 3)] == [True] * 3 and "(retry 4/3)" not in err
    assert [r["index"] for r in rows(tmp_path / "d" / "episodes.csv")] == ["0"]  # the finished chunk is kept


def test_more_spec_boundaries():
    for bad in ("friction=1,2", "alpha0_deg=uniform:1,2,3", "com_height_factor=0", "com_height_factor=-0.5"):
        with pytest.raises(sweep.SweepError):
            sweep.parse_spec(bad)
