"""One progress display for every long command: a tqdm bar on stderr.

Off when stderr is not a terminal (logs and CI stay clean) or when the command has --quiet.
"""

from __future__ import annotations

import sys

from tqdm import tqdm

QUIET = False  # set by the command line's --quiet


def bar(total: int, desc: str, unit: str = "episode", enabled: bool = True) -> tqdm:
    """A progress bar (a no-op object when disabled); update(n) after each finished unit, close() at the end."""
    return tqdm(
        total=total,
        desc=desc,
        unit=unit,
        file=sys.stderr,
        disable=QUIET or not enabled or not sys.stderr.isatty(),
        dynamic_ncols=True,
        leave=False,
    )


def steps(desc: str):
    """A callback progress(k, n) for runner.run_episode that drives a bar of simulated steps."""
    state = {"bar": None}

    def report(k: int, n: int) -> None:
        if state["bar"] is None:
            state["bar"] = bar(n, desc, unit="step")
        b = state["bar"]
        b.update(k - b.n)
        if k >= n:
            b.close()

    return report
