"""Checkpoints of `cslam run`, so that a long run that stops resumes where it was.

What is saved, at a map exchange (every robot's worker is drained there):
the pipeline (`CslamPipeline.state`: each robot's whole filter, the maps the
merger host holds and those in flight, finished robots, the link's generator,
the merge history) and the runner's own rows (memory samples, GIF frames),
with the step it was taken at.

What is not saved: the simulator. PyBullet's state, the robots' controllers
and the noise generators are rebuilt by running the simulation again from its
seed up to that step, without SLAM (the env is deterministic, and the
followers steer by the true poses, never by SLAM). That takes a small part of
the run: the simulator runs many times faster than the filters (BENCHMARKS.md).
The replay must land on the saved true poses bit for bit, or the resume is
refused (other code, or another platform).

A run resumed this way writes what the run would have written had it never
stopped; only the wall times and memory figures differ. The file is one
`.npz` of plain arrays and a JSON header, written atomically (`cslam.checkpoint`),
read without pickle (`cslam.io.pack`).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Callable

import numpy as np

from cslam.checkpoint import SaveSchedule, code_digest, fits, read, write
from cslam.errors import InputError
from cslam.io.pack import pack, unpack

FORMAT = 1
NAME = "checkpoint.npz"
PROGRESS = "progress.json"


def run_identity(cfg) -> dict:
    """What a resume must match: every option of the run (`RunConfig`), as JSON, and the code."""
    return {"run_config": dataclasses.asdict(cfg), "code": code_digest()}


class RunCheckpoints(SaveSchedule):
    """When `cslam run` saves, where, and reading it back.

    Args:
        out: the run's output folder (made at the first save).
        every_s: wall seconds between checkpoints, at least (`SaveSchedule.due`);
            0 saves at every map exchange.
        identity: `run_identity` of the run.
        on_save: called after each save with (pipeline, progress dict), e.g. to
            write the maps so far (`write_progress`).
    """

    def __init__(self, out: Path, every_s: float, identity: dict,
                 on_save: Callable[[object, dict], None] | None = None) -> None:
        super().__init__(every_s)
        self.path = Path(out) / NAME
        self.identity = identity
        self.on_save = on_save

    def save(self, pipeline, progress: dict, runner: dict) -> None:
        """Save `pipeline.state()` and the runner's rows, taken after step `progress["steps"]`."""
        t0 = time.perf_counter()
        arrays: dict[str, np.ndarray] = {}
        state = {"pipeline": pack(pipeline.state(), arrays), "runner": pack(runner, arrays)}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        write(self.path, {"format": FORMAT, "identity": self.identity, "progress": progress, "state": state}, arrays)
        if self.on_save is not None:
            self.on_save(pipeline, progress)
        self._saved(t0)

    def load(self) -> dict | None:
        """{"progress", "pipeline", "runner"} of the checkpoint, or None when there is none.

        Raises:
            InputError: unreadable or truncated, another format, or another run's.
        """
        if not self.path.exists():
            return None
        header, arrays = read(self.path, FORMAT, self.identity)
        try:
            state = header["state"]
            return {"progress": header["progress"], "pipeline": unpack(state["pipeline"], arrays),
                    "runner": unpack(state["runner"], arrays)}
        except (KeyError, ValueError, TypeError) as exc:
            raise InputError(f"{self.path}: checkpoint does not fit this version ({exc}); "
                             f"delete it to start afresh") from None

    def fits(self) -> bool:
        """Whether there is a checkpoint and it is this run's (same options and code), from its header only."""
        return fits(self.path, FORMAT, self.identity)

    def remove(self) -> None:
        """Drop the checkpoint and the progress file (the run finished: its outputs are complete)."""
        self.path.unlink(missing_ok=True)
        (self.path.parent / PROGRESS).unlink(missing_ok=True)


def write_progress(out: Path, pipeline, progress: dict) -> None:
    """The run's outputs so far, beside its checkpoint: each robot's latest map
    (`robot_i/map.yaml`), the latest merged map (`merged.yaml`) and `progress.json`
    (`"complete": false`, the step, sim time and merges). The finished run
    writes its own files over these and removes `progress.json`."""
    from cslam.commands.common import write_json
    from cslam.io.mapserver import save_map

    out = Path(out)
    for agent, grid in pipeline.latest_maps().items():
        (out / agent).mkdir(parents=True, exist_ok=True)
        save_map(out / agent / "map.yaml", grid)
    last = next((m for m in reversed(pipeline.merges) if m.result is not None), None)
    if last is not None and last.result.merged is not None:
        save_map(out / "merged.yaml", last.result.merged)
    write_json(out / PROGRESS, {"complete": False, **progress})
