"""Soak benchmark: a long `wipmj run` in constant memory (not a test; the figures go to
docs/performance.md). The paper scenario with noisy sensors and a 60 N push every minute, logged
at 10 Hz to MCAP; the run's resident memory is sampled from /proc while it runs.

    python scripts/soak.py [--duration 3600] [--log-rate 10]

Prints JSON: peak RSS, RSS once the loop runs (first MCAP chunk on disk) and at the end, MCAP
size, wall time and simulated steps per second.
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SCENARIO = """
name = "soak"
description = "Paper scenario, noisy sensors, a 60 N push for 0.1 s every minute."
duration_s = 3600.0
[initial]
theta_rad = -0.1
alpha_deg = 10.0
v_m_s = 0.05
[reference]
theta_rate_rad_s = 0.4
[sensors]
gyro_noise_rad_s = 0.01
gyro_bias_rad_s = 0.002
pitch_noise_deg = 0.1
pitch_bias_deg = 0.2
encoder_counts_per_rev = 4096
encoder_rate_noise_rad_s = 0.02
[push]
t_s = 60.0
duration_s = 0.1
force_n = 60.0
period_s = 60.0
[run]
seed = 1
"""


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def soak(duration: float, log_rate: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        sc, log = Path(tmp) / "soak.toml", Path(tmp) / "soak.mcap"
        sc.write_text(SCENARIO)
        cmd = [sys.executable, "-m", "wipmj", "run", str(sc), "--duration", str(duration), "--log-rate", str(log_rate),
               "--mcap", str(log), "--quiet"]  # fmt: skip
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        samples, start = [], None
        while proc.poll() is None:
            r = rss_mb(proc.pid)
            if r is not None:
                samples.append(r)
                if start is None and log.exists() and log.stat().st_size > 100_000:
                    start = r  # the loop is running: its first chunks are on disk
            time.sleep(0.1)
        wall = time.perf_counter() - t0
        out, err = proc.communicate()
        if proc.returncode not in (0, 1):
            raise SystemExit(f"wipmj run failed ({proc.returncode}): {err.strip()[-500:]}")
        return {
            "duration_s": duration,
            "log_rate_hz": log_rate,
            "peak_rss_mb": max(samples),
            "rss_start_mb": start,
            "rss_end_mb": samples[-1],
            "end_minus_start_mb": samples[-1] - start if start is not None else None,
            "mcap_mb": log.stat().st_size / 1e6,
            "wall_s": wall,
            "sim_steps_per_s": duration * 1000 / wall,
            "status_line": out.splitlines()[0] if out else "",
        }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=3600.0, help="simulated seconds (default 3600)")
    parser.add_argument("--log-rate", type=float, default=10.0, help="MCAP rate [Hz] (default 10)")
    args = parser.parse_args()
    print(json.dumps(soak(args.duration, args.log_rate), indent=2))
