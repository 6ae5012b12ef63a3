"""A disk that fills up, or an output that cannot be written: one line naming the file, exit 2,
and what was written before stays readable."""

import errno
import os
import resource
import signal
import subprocess
import sys

import pytest

from wipmj import output


def _file_size_limit(limit_bytes: int):
    """preexec_fn: files of this process stop growing at limit_bytes (writes past it fail with EFBIG,
    as they fail with ENOSPC on a full disk), the signal that would kill it for that ignored."""

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    return limit


def test_an_mcap_that_fills_its_disk_is_one_line_exit_2_and_readable_up_to_there(tmp_path):
    log = tmp_path / "run.mcap"
    r = subprocess.run(
        [sys.executable, "-m", "wipmj", "run", "paper", "--duration", "5", "--mcap", str(log), "--quiet"],
        capture_output=True, text=True, preexec_fn=_file_size_limit(300_000),
    )  # fmt: skip
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"wipmj run: error: cannot write {log}: File too large (errno 27)"]
    from wipmj.logs import mcaplog

    data = mcaplog.read_log(log, topics={"/truth"})
    assert not data.complete and data.counts["/truth"] > 0  # the chunks before the failure


def test_a_report_that_cannot_be_written_keeps_the_previous_one(tmp_path, monkeypatch):
    report = tmp_path / "report.json"
    output.write_json(report, {"passed": True})
    real = output.tempfile.mkstemp

    def on_a_full_disk(*args, **kwargs):  # the temporary file is a real one on a full device
        fd, name = real(*args, **kwargs)
        os.dup2(os.open("/dev/full", os.O_WRONLY), fd)
        return fd, name

    monkeypatch.setattr(output.tempfile, "mkstemp", on_a_full_disk)
    with pytest.raises(output.OutputError, match=f"cannot write {report}: No space left on device"):
        output.write_json(report, {"passed": False, "padding": "x" * 10_000})
    monkeypatch.undo()
    assert report.read_text().strip() == '{\n  "passed": true\n}'  # atomic: the old report is intact
    assert [p.name for p in tmp_path.iterdir()] == ["report.json"]  # and no temporary file left


def test_a_figure_that_cannot_be_written_is_an_output_error(tmp_path, monkeypatch):
    import matplotlib.figure

    from wipmj.studies import plots

    def full(self, *args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", full)
    with pytest.raises(output.OutputError, match="cannot write .*fig.png: Read-only file system"):
        plots.plot_episodes([], [], tmp_path / "fig.png")
