"""Where the tests find the real CARMEN logs, and the whole-log run they share."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

#: $CSLAM_DATASETS, else ../shared/datasets beside the repository (as `cslam bench`).
DATASETS = Path(os.environ.get("CSLAM_DATASETS", Path(__file__).resolve().parents[3] / "shared" / "datasets"))


def whole_log_relation_error(name: str, profile: str = "sick", seed: int = 0, config=None) -> tuple[dict, dict]:
    """Run the filter over a whole log of DATASETS and score it against its relations.

    Args:
        name: the log's folder and stem (e.g. "aces").
        profile: SLAM profile.
        seed: the filter's seed.
        config: a SlamConfig to run instead of the profile.
    Returns:
        (relation error dict, `run_filter`'s result); skips the test when the log is absent.
    """
    from cslam.config import get_profile
    from cslam.io.logs import read_log
    from cslam.relations import load_relations, relation_error
    from cslam.slam_log import run_filter

    clf = DATASETS / name / f"{name}.clf"
    if not clf.exists():
        pytest.skip(f"{clf} not present")
    log = read_log(clf)
    run = run_filter(log.readings, log.spec, config or get_profile(profile), seed=seed, progress=False)
    return relation_error(run["t"], run["poses"], load_relations(clf.with_suffix(".relations"))), run
