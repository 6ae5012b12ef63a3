"""A disk that fills up, or an output that cannot be written: one line naming the file, exit 2,
and what was written before stays readable."""

import errno
import subprocess
import sys
from pathlib import Path

import pytest

from wipmj import output


def test_an_mcap_on_a_full_device_is_one_line_and_exit_2():
    # /dev/full accepts the open and fails every write with ENOSPC, as a full disk does.
    r = subprocess.run(
        [sys.executable, "-m", "wipmj", "run", "paper", "--duration", "1", "--mcap", "/dev/full", "--quiet"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "wipmj run: error: cannot write /dev/full: No space left on device (errno 28)"
    ]


def test_a_report_that_cannot_be_written_keeps_the_previous_one(tmp_path, monkeypatch):
    report = tmp_path / "report.json"
    output.write_json(report, {"passed": True})

    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Path, "write_text", full)
    with pytest.raises(output.OutputError, match=f"cannot write {report}: No space left on device"):
        output.write_json(report, {"passed": False})
    monkeypatch.undo()
    assert report.read_text().strip() == '{\n  "passed": true\n}'  # atomic: the old report is intact


def test_a_figure_that_cannot_be_written_is_an_output_error(tmp_path, monkeypatch):
    import matplotlib.figure

    from wipmj import plots

    def full(self, *args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", full)
    with pytest.raises(output.OutputError, match="cannot write .*fig.png: Read-only file system"):
        plots.plot_episodes([], [], tmp_path / "fig.png")
