"""Atomic writes: a file is replaced whole or not at all, whatever stops the writer."""

from __future__ import annotations

import signal
import stat
import subprocess
import sys

import pytest

from cslam.io.atomic import atomic_file, atomic_write


def _leftovers(folder, name):
    return [p.name for p in folder.iterdir() if p.name.startswith(f".{name}.")]


def test_replaces_the_file_whole(tmp_path):
    path = tmp_path / "metrics.json"
    path.write_text("old")
    with atomic_file(path) as f:
        f.write("new ")
        assert path.read_text() == "old"  # untouched until the block ends
        f.write("content")
    assert path.read_text() == "new content"
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
    assert _leftovers(tmp_path, "metrics.json") == []
    atomic_write(path, b"\x00\x01")
    assert path.read_bytes() == b"\x00\x01"


def test_an_error_while_writing_keeps_the_old_file(tmp_path):
    path = tmp_path / "map.pgm"
    path.write_bytes(b"old map")
    with pytest.raises(RuntimeError, match="disk full"):
        with atomic_file(path, "wb") as f:
            f.write(b"half a ")
            raise RuntimeError("disk full")
    assert path.read_bytes() == b"old map"
    assert _leftovers(tmp_path, "map.pgm") == []  # the temporary file is removed


def test_a_kill_while_writing_keeps_the_old_file(tmp_path):
    """SIGKILL mid-write (no clean-up can run): the target is the old file, whole."""
    path = tmp_path / "checkpoint.npz"
    path.write_bytes(b"old checkpoint")
    code = (
        "import os, signal, sys\n"
        "from cslam.io.atomic import atomic_file\n"
        "with atomic_file(sys.argv[1], 'wb') as f:\n"
        "    f.write(b'x' * 1_000_000)\n"
        "    f.flush()\n"
        "    os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True)
    assert proc.returncode == -signal.SIGKILL
    assert path.read_bytes() == b"old checkpoint"
    # What a kill leaves: one hidden temporary file beside it, never the target half-written.
    left = _leftovers(tmp_path, "checkpoint.npz")
    assert len(left) == 1 and left[0].endswith(".tmp")
    assert (tmp_path / left[0]).stat().st_size == 1_000_000
