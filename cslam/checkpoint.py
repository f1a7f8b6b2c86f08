"""Checkpoints of a long filter run, so that a run that stops resumes where it was.

A checkpoint is the whole filter state (`Rbpf.state`: particles, weights, the
tiles of every map, the trajectory tree, the generator) plus how far into the
input the run got, in one `.npz` written atomically (temporary file, then
rename), so a crash while saving leaves the previous checkpoint intact. A run
resumed from it gives the same result, bit for bit, as one that never stopped.

Why not pickle: loading a pickle runs code from the file. Here the arrays are
read with `allow_pickle=False` and the scalars from a JSON header, so a
checkpoint can hold nothing but numbers.

What a checkpoint must match to be resumed (`identity`): the input (a digest of
its readings), the configuration, the seed, the code (`code_digest`) and the
format version; anything else is refused with an error naming the field, never
silently mixed.
"""

from __future__ import annotations

import functools
import hashlib
import json
import time
import zipfile
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from cslam.config import SlamConfig
from cslam.errors import InputError
from cslam.io.atomic import atomic_file
from cslam.rbpf import Rbpf
from cslam.scan import ScanSpec

FORMAT = 2  # 2: map tiles channel-first ([K, 4, T, T])
MAX_COST_SHARE = 0.05  # of wall time spent saving, at most (see `Checkpoints.due`)
_DIGEST_STRIDE = 64  # readings whose ranges enter the input digest (every time and odometry pose does)


def readings_digest(readings: Sequence) -> str:
    """A digest that tells two inputs apart: every reading's time and odometry,
    and the ranges of every 64th (hashing all ranges of a long bag would cost
    seconds for no real gain)."""
    h = hashlib.sha1()
    h.update(np.int64(len(readings)).tobytes())
    h.update(np.array([r.t for r in readings], dtype=np.float64).tobytes())
    h.update(np.array([r.odom_pose for r in readings], dtype=np.float64).reshape(-1).tobytes())
    for r in readings[::_DIGEST_STRIDE]:
        h.update(np.asarray(r.ranges_m, dtype=np.float64).tobytes())
    return h.hexdigest()


@functools.lru_cache(maxsize=None)
def code_digest() -> str:
    """A digest of the `cslam` package's Python sources (`source_digest`), once per process.

    A checkpoint records it, so that state saved by other code is not resumed
    (a changed filter would otherwise go on from the old one's state, and the
    run would be neither). Any edit of a source file changes it, comments too.
    The simulator's code is not in it: `cslam run` replays the simulation and
    checks the true poses bit for bit instead.
    """
    return source_digest(Path(__file__).resolve().parent)


def source_digest(root: Path) -> str:
    """sha1 over every `.py` file under `root`: its path relative to `root` and its bytes."""
    root = Path(root)
    h = hashlib.sha1()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(hashlib.sha1(path.read_bytes()).digest())
    return h.hexdigest()


def save(path: Path, f: Rbpf, identity: dict, progress: dict) -> None:
    """Write the filter's state and `progress` (readings done, time spent) atomically.

    Args:
        path: the checkpoint file (`.npz`).
        f: the filter, between two updates.
        identity: what a resume must match (see module docstring).
        progress: JSON-able counters of the run, e.g. {"readings_done": k}.
    """
    arrays, scalars = f.state()
    write(path, {"format": FORMAT, "identity": identity, "progress": progress, "filter": scalars}, arrays)


def load(path: Path, spec: ScanSpec, config: SlamConfig, identity: dict) -> tuple[Rbpf, dict]:
    """A filter restored from `path`, and the progress saved with it.

    Raises:
        InputError: the file is unreadable or truncated, of another format, or made
            for another input, configuration or seed (the message names the field).
    """
    path = Path(path)
    header, arrays = read(path, FORMAT, identity)
    f = Rbpf(spec, config, np.random.default_rng(0))
    try:
        f.load_state(arrays, header["filter"])
    except (KeyError, ValueError, TypeError) as exc:
        raise InputError(f"{path}: checkpoint does not fit this filter ({exc})") from None
    return f, header.get("progress", {})


def write(path: Path, header: dict, arrays: dict[str, np.ndarray]) -> None:
    """Write `arrays` and the JSON `header` as one `.npz`, atomically."""
    arrays = dict(arrays)
    arrays["header_json"] = np.array(json.dumps(header))
    with atomic_file(Path(path), "wb") as fh:
        np.savez(fh, **arrays)


def read(path: Path, fmt: int, identity: dict) -> tuple[dict, dict[str, np.ndarray]]:
    """(header, arrays) of a checkpoint `write` made, checked against `fmt` and `identity`.

    Raises:
        InputError: the file is unreadable or truncated, of another format, or made
            for another identity (the message names the field that differs).
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        header = json.loads(str(arrays.pop("header_json")))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(f"{path}: not a readable checkpoint ({exc}); delete it to start afresh") from None
    _check(path, header, fmt, identity)
    return header, arrays


def fits(path: Path, fmt: int, identity: dict) -> bool:
    """Whether `read` would take the checkpoint at `path`, reading only its header
    (a large filter's arrays are not loaded; a truncated array still fails `read`)."""
    try:
        with np.load(Path(path), allow_pickle=False) as z:
            header = json.loads(str(z["header_json"]))
        _check(Path(path), header, fmt, identity)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, InputError):
        return False
    return True


def _check(path: Path, header: dict, fmt: int, identity: dict) -> None:
    if header.get("format") != fmt:
        raise InputError(f"{path}: checkpoint format {header.get('format')!r}, this version reads {fmt}")
    saved = header.get("identity", {})
    identity = json.loads(json.dumps(identity))  # as saved: tuples become lists
    for key in sorted(set(identity) | set(saved)):
        if saved.get(key) != identity.get(key):
            raise InputError(f"{path}: checkpoint made with another {key} than this run "
                             f"({_short(saved.get(key))} vs {_short(identity.get(key))}); "
                             f"delete it or run without --resume")


def _short(value) -> str:
    text = json.dumps(value, sort_keys=True, default=str)
    return text if len(text) <= 60 else text[:57] + "..."


class SaveSchedule:
    """When a long job saves: every `every_s` wall seconds, at least, and never
    more than `MAX_COST_SHARE` of the time (see `due`).

    Args:
        every_s: wall seconds between saves, at least; 0 saves at every chance.
    Raises:
        InputError: every_s negative or NaN.
    """

    def __init__(self, every_s: float) -> None:
        if not every_s >= 0:
            raise InputError(f"--checkpoint-every: must be >= 0 seconds, got {every_s}")
        self.every_s = float(every_s)
        self.n_saved = 0
        self._last = time.perf_counter()
        self._last_cost_s = 0.0

    def due(self) -> bool:
        """Whether to save now: `every_s` has passed, and (for `every_s` > 0) at
        least `1 / MAX_COST_SHARE` times the last save's own duration, so that
        saving a large filter (600 particles: 0.6 GB, about 6 s here) takes at
        most that share of the run."""
        since = time.perf_counter() - self._last
        return since >= self.every_s and (self.every_s == 0 or since >= self._last_cost_s / MAX_COST_SHARE)

    def _saved(self, t0: float) -> None:
        """Count a save that began at perf_counter() `t0` and has just ended."""
        self.n_saved += 1
        self._last = time.perf_counter()
        self._last_cost_s = self._last - t0


class Checkpoints(SaveSchedule):
    """When a filter run saves, and where.

    Args:
        path: the checkpoint file.
        every_s: wall seconds between checkpoints, at least (see `due`); 0 saves
            after every processed scan.
        identity: what a resume must match.
        on_save: called after each save with (filter, progress dict), e.g. to
            write the map and trajectory so far.
    """

    def __init__(self, path: Path, every_s: float, identity: dict,
                 on_save: Callable[[Rbpf, dict], None] | None = None) -> None:
        super().__init__(every_s)
        self.path = Path(path)
        self.identity = identity
        self.on_save = on_save

    def save(self, f: Rbpf, progress: dict) -> None:
        t0 = time.perf_counter()
        save(self.path, f, self.identity, progress)
        if self.on_save is not None:
            self.on_save(f, progress)
        self._saved(t0)

    def load(self, spec: ScanSpec, config: SlamConfig) -> tuple[Rbpf, dict] | None:
        """The saved filter and progress, or None when there is no checkpoint."""
        if not self.path.exists():
            return None
        return load(self.path, spec, config, self.identity)

    def remove(self) -> None:
        """Drop the checkpoint (the run finished: its outputs are complete)."""
        self.path.unlink(missing_ok=True)
