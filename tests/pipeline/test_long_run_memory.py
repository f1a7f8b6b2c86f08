"""What a long run keeps: one merged map (not one per exchange), compact per-reading
rows, and a memory breakdown per exchange in metrics.json."""

import numpy as np
import pytest

from cslam.maps import OccupancyMap
from cslam.memory import RowBuffer
from cslam.runner import RunConfig, evaluate, rss_growth, simulate


@pytest.fixture(scope="module")
def run():
    cfg = RunConfig(world="lab", robots=2, particles=10, ann="none", kinematic=True, merge_every_s=5.0, seed=5,
                    steps=100, workers="process")
    data = simulate(cfg, progress=False)
    return data, evaluate(data)


def test_only_the_latest_exchange_keeps_its_merged_map(run):
    data, m = run
    merges = data.result.merges
    assert len(merges) >= 3
    assert isinstance(merges[-1].result.merged, OccupancyMap)
    assert all(rec.result.merged is None for rec in merges[:-1])
    # Transforms stay on every record (the fault tests read them per exchange).
    assert all([t.name for t in rec.result.transforms] == ["robot_0", "robot_1"] for rec in merges)
    assert m["merged"]["n_merges"] == len(merges) and "map_err_mean_m" in m["merged"]


def test_metrics_break_memory_down_per_exchange(run):
    data, m = run
    r = m["run"]
    mem = r["memory_samples"]
    n = len(mem["t_s"])
    assert n == len(r["rss_mb_samples"]) >= 4  # the start and every exchange (5 s of 20 s)
    assert mem["t_s"][1:4] == [5.0, 10.0, 15.0]
    for a in ("robot_0", "robot_1"):
        s = mem[a]
        assert s["tiles_in_use"][0] is None  # no snapshot before the first exchange
        tiles = [v for v in s["tiles_in_use"] if v is not None]
        assert len(tiles) == n - 1 and all(0 < v <= p for v, p in zip(tiles, s["pool_tiles"][1:]))
        nodes = s["tree_nodes"][1:]
        assert all(0 < v <= c for v, c in zip(nodes, s["tree_capacity_nodes"][1:]))
        assert s["readings"][1:4] == [25, 50, 75]  # 5 s of 0.2 s scans per exchange
        # The filter's rows (time 8, odometry 24 bytes a reading, one 4096-row block each
        # so far) are the only per-reading rows: the worker keeps no copy of its own.
        assert s["per_reading_mb"][-1] == pytest.approx(4096 * (8 + 24) * 1e-6, abs=1e-3)
        assert "worker_rows_mb" not in s
        # Each worker lives in its own process, whose resident memory is reported apart,
        # with its anonymous part (the rest is file pages: libraries, code).
        assert all(50 < v < 2000 for v in s["rss_mb"][1:])
        assert all(10 < an < v for an, v in zip(s["anon_rss_mb"][1:], s["rss_mb"][1:]))
    assert len(r["anon_rss_mb_samples"]) == n
    assert all(0 < an < v for (_, an), (_, v) in zip(r["anon_rss_mb_samples"], r["rss_mb_samples"]))
    assert all(0 < an < v for an, v in zip(mem["anon_rss_mb_main"], mem["rss_mb_main"]))
    for key in ("rss_mb_first_exchange", "rss_growth_mb_per_h", "anon_rss_mb_first_exchange",
                "anon_rss_growth_mb_per_h"):
        assert np.isfinite(r[key]), key


def test_rss_growth_is_the_slope_after_start_up():
    # Start-up (t = 0) is left out; then 10 MB more every 30 min of sim time: 20 MB/h.
    g = rss_growth([(0.0, 100.0), (60.0, 900.0), (1860.0, 910.0), (3660.0, 920.0)])
    assert g["rss_mb_first_exchange"] == 900.0
    assert g["rss_growth_mb_per_h"] == pytest.approx(20.0, rel=1e-9)
    assert np.isnan(rss_growth([(0.0, 100.0), (60.0, 900.0)])["rss_growth_mb_per_h"])
    assert np.isnan(rss_growth([])["rss_mb_first_exchange"])
    assert set(rss_growth([], "anon_rss")) == {"anon_rss_mb_first_exchange", "anon_rss_growth_mb_per_h"}


def test_row_buffer_grows_by_blocks_and_copies():
    rows = RowBuffer(3, block_rows=2)
    for i in range(5):
        rows.append([i, 2 * i, 3 * i])
    out = rows.array()
    assert out.shape == (5, 3) and out[:, 0].tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert out[4].tolist() == [4.0, 8.0, 12.0]
    assert rows.nbytes == 3 * 2 * 3 * 8  # three blocks of 2 rows
    out[0, 0] = 99.0
    assert rows.array()[0, 0] == 0.0  # a copy, not a view
    ints = RowBuffer(dtype=np.int64, block_rows=1)
    ints.append(7)
    ints.append(9)
    assert ints.array().dtype == np.int64 and ints.array().tolist() == [7, 9]
    assert len(ints) == 2 and RowBuffer().array().shape == (0,) and RowBuffer(3).array().shape == (0, 3)
    with pytest.raises(ValueError, match="block_rows"):
        RowBuffer(block_rows=0)


def test_row_buffer_never_moves_rows_already_written():
    # Growth adds a block and leaves the earlier ones in place (no copy, nothing freed).
    rows = RowBuffer(block_rows=4)
    for i in range(4):
        rows.append(float(i))
    first = rows._blocks[0]
    for i in range(4, 4 * 50):
        rows.append(float(i))
    assert rows._blocks[0] is first and len(rows._blocks) == 50
    assert rows.array().tolist() == [float(i) for i in range(200)]
    assert rows.nbytes == 200 * 8
