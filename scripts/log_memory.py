"""Peak memory and wall time of `wipmj replay` and `wipmj inspect` against the log's length.

Records the paper scenario at every physics step for each duration, then runs both commands under
/usr/bin/time -v (peak RSS of the whole process: Python, numba, MuJoCo and rerun-sdk included).
docs/logging.md quotes the numbers. A 1 h log is 1.9 GB on disk and takes ~1 min to record.

    python scripts/log_memory.py                      # 60 s and 3600 s logs, ~6 min
    python scripts/log_memory.py --durations 60 600
"""

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

WIPMJ = [sys.executable, "-m", "wipmj"]


def measured(argv: list[str]) -> tuple[float, float]:
    """(peak RSS [MB], wall time [s]) of a command, from GNU time's report."""
    done = subprocess.run(["/usr/bin/time", "-v", *argv], capture_output=True, text=True, check=True)
    peak_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", done.stderr).group(1))
    clock = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([\d:.]+)", done.stderr).group(1)
    seconds = sum(float(x) * 60**i for i, x in enumerate(reversed(clock.split(":"))))
    return peak_kb / 1024, seconds


parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--durations", type=float, nargs="+", default=[60.0, 3600.0], metavar="S")
args = parser.parse_args()
print("| log | size on disk | replay peak RSS | replay time | inspect peak RSS | inspect time |")
print("|---|---|---|---|---|---|")
with tempfile.TemporaryDirectory() as tmp:
    for duration in args.durations:
        log, rrd = Path(tmp) / "run.mcap", Path(tmp) / "run.rrd"
        subprocess.run([*WIPMJ, "run", "paper", "--duration", str(duration), "--mcap", str(log), "-q"],
                       check=True, capture_output=True)  # fmt: skip
        replay_mb, replay_s = measured([*WIPMJ, "replay", str(log), "--rrd", str(rrd), "-q"])
        inspect_mb, inspect_s = measured([*WIPMJ, "inspect", str(log), "-q"])
        size_mib = log.stat().st_size / 2**20
        print(f"| {duration:g} s at 1 kHz | {size_mib:.0f} MiB | {replay_mb:.0f} MB | {replay_s:.0f} s "
              f"| {inspect_mb:.0f} MB | {inspect_s:.0f} s |", flush=True)  # fmt: skip
        log.unlink()
        rrd.unlink()
