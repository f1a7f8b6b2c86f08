"""Progress output: in place on a terminal, whole lines in a log file."""

import io

import cslam.progress as progress
from cslam.progress import is_terminal, progress_bar


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_log_stream_gets_whole_lines_not_carriage_returns(monkeypatch):
    monkeypatch.setattr(progress, "LOG_INTERVAL_S", 0.0)  # a line at every update
    out = io.StringIO()
    bar = progress_bar(total=5, desc="job", unit="step", stream=out)
    for _ in range(5):
        bar.update(1)
    bar.close()
    text = out.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert len(lines) >= 2
    assert all(line.startswith("job:") for line in lines)
    assert "5/5" in lines[-1]


def test_log_stream_is_throttled_to_the_interval():
    out = io.StringIO()
    bar = progress_bar(total=10_000, desc="job", stream=out)
    for _ in range(10_000):
        bar.update(1)
    bar.close()
    # Within the 30 s interval: the first frame and the final one only.
    assert len(out.getvalue().splitlines()) <= 3


def test_terminal_keeps_in_place_redraws():
    out = _Tty()
    assert is_terminal(out)
    bar = progress_bar(total=3, desc="job", stream=out, mininterval_s=0.0)
    for _ in range(3):
        bar.update(1)
    bar.close()
    assert "\r" in out.getvalue()


def test_disabled_bar_prints_nothing():
    out = io.StringIO()
    bar = progress_bar(total=3, desc="job", stream=out, enabled=False)
    bar.update(3)
    bar.close()
    assert out.getvalue() == ""


def test_wraps_an_iterable():
    out = io.StringIO()
    assert list(progress_bar(range(4), desc="it", stream=out)) == [0, 1, 2, 3]


def test_a_resumed_job_starts_its_bar_where_it_was(monkeypatch):
    monkeypatch.setattr(progress, "LOG_INTERVAL_S", 0.0)
    out = io.StringIO()
    for _ in progress_bar(range(7, 10), total=10, initial=7, desc="slam", stream=out):
        pass
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("slam:") and "7/10" in lines[0]
    assert "10/10" in lines[-1]
