"""The ANN data set on disk: one `data.npz` of per-beam columns + `manifest.json`.

Columns (one row per beam that returned, all the same length):

- ``raw_m`` float32: the range the sensor reported (what the robot sees).
- ``intensity`` float32: the reported intensity.
- ``angle_rad`` float32: the beam bearing in the laser frame.
- ``incidence_est_rad`` float32: incidence estimated from the neighbouring
  beams of the same raw scan (`cslam.ann.features.estimate_incidence`).
- ``true_m`` float32: the noise-free range (the target).
- ``debiased_m`` float32: true range + the random part of the noise only (the
  noise floor no correction can beat); NaN where unknown (imported real data).
- ``unit_id`` int64: the sensor unit, ``seed * 10000 + k`` for unit k drawn by
  a generator seeded with ``seed``, so data sets made with other seeds never
  share a unit id.
- ``world_id`` int32: index into the manifest's ``worlds`` list.

`manifest.json`: ``format`` ("cslam-ann-data/1"), ``profile``, ``seed``,
``mode`` (rig, route, csv or a '+'-joined mix), ``counts`` (rows, per unit,
per world), ``units`` (ids), ``worlds`` (names: "rig" for the calibration rig,
a world name or map YAML path for route data, "csv:<file>" for imports).

Splits are by sensor unit and by world (`split_by_unit_and_world`): held-out
rows come only from held-out units in held-out worlds, and training rows from
neither.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from cslam.errors import InputError
from cslam.io.jsonfile import read_json

FORMAT = "cslam-ann-data/1"
DATA_FILE = "data.npz"
MANIFEST_FILE = "manifest.json"
COLUMNS: dict[str, type] = {
    "raw_m": np.float32,
    "intensity": np.float32,
    "angle_rad": np.float32,
    "incidence_est_rad": np.float32,
    "true_m": np.float32,
    "debiased_m": np.float32,
    "unit_id": np.int64,
    "world_id": np.int32,
}
UNIT_ID_STRIDE = 10000


def unit_id_of(seed: int, index: int) -> int:
    """The data-set-wide id of unit `index` drawn under `seed`."""
    return int(seed) * UNIT_ID_STRIDE + int(index)


@dataclass
class AnnDataset:
    """Per-beam rows plus their manifest facts.

    Attributes:
        columns: name -> 1-D array, all of one length (see module docstring).
        worlds: world names; ``columns["world_id"]`` indexes this list.
        profile: sensor profile name.
        seed: generator seed (None for a mix).
        mode: how the rows were made.
        extra: more manifest keys.
    """

    columns: dict[str, np.ndarray]
    worlds: list[str]
    profile: str = "lds01"
    seed: int | None = None
    mode: str = "rig"
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        missing = [c for c in COLUMNS if c not in self.columns]
        if missing:
            raise ValueError(f"data set lacks columns {missing}")
        self.columns = {c: np.ascontiguousarray(self.columns[c], dtype=t) for c, t in COLUMNS.items()}
        lengths = {c: v.shape for c, v in self.columns.items()}
        if len({s for s in lengths.values()}) != 1 or self.columns["raw_m"].ndim != 1:
            raise ValueError(f"data set columns must be 1-D of one length, got {lengths}")

    def __len__(self) -> int:
        return int(self.columns["raw_m"].size)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def unit_ids(self) -> list[int]:
        return [int(u) for u in np.unique(self.columns["unit_id"])]

    @property
    def world_names(self) -> list[str]:
        """Names of the worlds that actually have rows."""
        return [self.worlds[i] for i in np.unique(self.columns["world_id"])]

    def row_world_names(self) -> np.ndarray:
        return np.asarray(self.worlds, dtype=object)[self.columns["world_id"]]

    def subset(self, mask: np.ndarray) -> "AnnDataset":
        return AnnDataset({c: v[mask] for c, v in self.columns.items()}, list(self.worlds), self.profile, self.seed, self.mode, dict(self.extra))

    def manifest(self) -> dict[str, Any]:
        uid, ucount = np.unique(self.columns["unit_id"], return_counts=True)
        wid, wcount = np.unique(self.columns["world_id"], return_counts=True)
        return {
            "format": FORMAT,
            "profile": self.profile,
            "seed": self.seed,
            "mode": self.mode,
            "columns": list(COLUMNS),
            "counts": {
                "rows": len(self),
                "per_unit": {str(int(u)): int(c) for u, c in zip(uid, ucount)},
                "per_world": {self.worlds[int(w)]: int(c) for w, c in zip(wid, wcount)},
            },
            "units": [int(u) for u in uid],
            "worlds": list(self.worlds),
            **self.extra,
        }


def make_dataset(rows: dict[str, list[np.ndarray]], worlds: list[str], **kw: Any) -> AnnDataset:
    """Concatenate lists of per-chunk column arrays into a data set."""
    cols = {c: (np.concatenate(rows[c]) if rows.get(c) else np.zeros(0, dtype=t)) for c, t in COLUMNS.items()}
    return AnnDataset(cols, worlds, **kw)


def save_dataset(out_dir: Path, ds: AnnDataset) -> Path:
    """Write `data.npz` (compressed) and `manifest.json` into `out_dir`."""
    from cslam.commands.common import write_json

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out_dir / DATA_FILE, **ds.columns)
    write_json(out_dir / MANIFEST_FILE, ds.manifest())
    return out_dir


def load_dataset(path: Path) -> AnnDataset:
    """Read a data set folder (or its `data.npz`); pickled objects are never loaded.

    Raises:
        InputError: missing/corrupt files, missing columns or manifest fields (named).
    """
    path = Path(path)
    folder = path.parent if path.name == DATA_FILE else path
    mpath, dpath = folder / MANIFEST_FILE, folder / DATA_FILE
    for p in (mpath, dpath):
        if not p.is_file():
            raise InputError(f"{p}: no such file (a data set folder holds {DATA_FILE} and {MANIFEST_FILE})")
    manifest = read_json(mpath)
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise InputError(f"{mpath}: field 'format' must be {FORMAT!r}")
    worlds = manifest.get("worlds")
    if not isinstance(worlds, list) or not all(isinstance(w, str) for w in worlds):
        raise InputError(f"{mpath}: field 'worlds' must be a list of names")
    try:
        with np.load(dpath, allow_pickle=False) as npz:
            cols = {}
            for c in COLUMNS:
                if c not in npz.files:
                    raise InputError(f"{dpath}: missing column {c!r}")
                cols[c] = npz[c]
    except InputError:
        raise
    except Exception as exc:
        raise InputError(f"{dpath}: corrupt or unreadable data file ({type(exc).__name__}: {exc})") from None
    try:
        ds = AnnDataset(cols, worlds, str(manifest.get("profile", "lds01")), manifest.get("seed"), str(manifest.get("mode", "?")))
    except ValueError as exc:
        raise InputError(f"{dpath}: {exc}") from None
    if len(ds) and (ds["world_id"].min() < 0 or ds["world_id"].max() >= len(worlds)):
        raise InputError(f"{dpath}: column 'world_id' indexes beyond the manifest's {len(worlds)} worlds")
    return ds


def concat_datasets(parts: Sequence[AnnDataset]) -> AnnDataset:
    """One data set from several, re-indexing worlds by name.

    Raises:
        InputError: parts made for different sensor profiles.
    """
    if not parts:
        raise InputError("no data sets given")
    profiles = {p.profile for p in parts}
    if len(profiles) > 1:
        raise InputError(f"data sets are for different sensor profiles: {sorted(profiles)}")
    worlds: list[str] = []
    rows: dict[str, list[np.ndarray]] = {c: [] for c in COLUMNS}
    for p in parts:
        remap = np.array([worlds.index(w) if w in worlds else (worlds.append(w) or len(worlds) - 1) for w in p.worlds], dtype=np.int32)
        for c in COLUMNS:
            rows[c].append(remap[p[c]] if c == "world_id" and len(p) else p[c])
    seeds = {p.seed for p in parts}
    modes = sorted({p.mode for p in parts})
    return make_dataset(rows, worlds, profile=parts[0].profile, seed=seeds.pop() if len(seeds) == 1 else None, mode="+".join(modes))


def load_datasets(paths: Sequence[Path]) -> AnnDataset:
    """Load and concatenate several data set folders."""
    return concat_datasets([load_dataset(Path(p)) for p in paths])


def split_by_unit_and_world(
    ds: AnnDataset,
    *,
    test_units: Sequence[int] = (),
    test_worlds: Sequence[str] = (),
    val_fraction: float = 0.2,
    seed: int = 0,
) -> tuple[AnnDataset, AnnDataset, AnnDataset]:
    """Split into (train, val, test) with no sensor unit or world shared with test.

    Test rows are those of a test unit in a test world (any world if no test
    worlds are named; any unit if no test units are); training and validation
    rows are from neither a test unit nor a test world, and rows that mix one
    held-out and one seen factor are dropped. Validation takes whole units
    when there are at least 3 training units, else random rows.

    Raises:
        InputError: a named unit or world that the data set lacks, or an empty training split.
    """
    uid, wname = ds["unit_id"], ds.row_world_names()
    for u in test_units:
        if int(u) not in ds.unit_ids:
            raise InputError(f"--test-units: unit {u} is not in the data (units: {ds.unit_ids})")
    for w in test_worlds:
        if w not in ds.world_names:
            raise InputError(f"--test-worlds: world {w!r} is not in the data (worlds: {ds.world_names})")
    in_tu = np.isin(uid, np.asarray(list(test_units), dtype=np.int64))
    in_tw = np.isin(wname, np.asarray(list(test_worlds), dtype=object))
    if test_units or test_worlds:
        test_mask = (in_tu if test_units else True) & (in_tw if test_worlds else True)
        test_mask = np.broadcast_to(test_mask, uid.shape)
    else:
        test_mask = np.zeros(uid.shape, dtype=bool)
    pool = ~in_tu & ~in_tw
    rng = np.random.default_rng(seed)
    pool_units = np.unique(uid[pool])
    if pool_units.size == 0:
        raise InputError("the training split is empty: every unit or world is held out")
    if pool_units.size >= 3:
        n_val = max(1, int(round(val_fraction * pool_units.size)))
        val_units = rng.choice(pool_units, size=n_val, replace=False)
        val_mask = pool & np.isin(uid, val_units)
    else:
        val_mask = pool & (rng.random(uid.size) < val_fraction)
    train_mask = pool & ~val_mask
    return ds.subset(train_mask), ds.subset(val_mask), ds.subset(test_mask)


def import_csv(path: Path, *, unit_id: int = 0, profile: str = "lds01") -> AnnDataset:
    """Real calibration data, CSV columns ``true_m,raw_m,intensity,angle_deg``.

    A header line with those names is optional; '#' lines and blank lines are
    skipped; rows whose ``raw_m`` is 0 (no return) are dropped. Incidence is
    not known per row and is set to 0 (head-on, as on a calibration rig);
    ``debiased_m`` is NaN (the noise floor of real data is unknown).

    Raises:
        InputError: ``file:line: ...`` for a wrong field count, a non-number,
            NaN/inf, a non-positive true range or a negative raw range.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such CSV file")
    names = ["true_m", "raw_m", "intensity", "angle_deg"]
    vals: list[tuple[float, float, float, float]] = []
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file") from None
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        fields = [f.strip() for f in s.split(",")]
        if [f.lower() for f in fields] == names:
            continue
        if len(fields) != 4:
            raise InputError(f"{path}:{lineno}: expected 4 fields ({','.join(names)}), got {len(fields)}")
        row = []
        for name, f in zip(names, fields):
            try:
                v = float(f)
            except ValueError:
                raise InputError(f"{path}:{lineno}: field {name!r} is not a number: {f!r}") from None
            if not np.isfinite(v):
                raise InputError(f"{path}:{lineno}: field {name!r} is not finite: {f!r}")
            row.append(v)
        if row[0] <= 0:
            raise InputError(f"{path}:{lineno}: field 'true_m' must be > 0, got {row[0]}")
        if row[1] < 0:
            raise InputError(f"{path}:{lineno}: field 'raw_m' must be >= 0 (0 = no return), got {row[1]}")
        vals.append(tuple(row))  # type: ignore[arg-type]
    if not vals:
        raise InputError(f"{path}: no data rows")
    a = np.asarray(vals, dtype=np.float64)
    a = a[a[:, 1] > 0]
    n = a.shape[0]
    cols = {
        "raw_m": a[:, 1],
        "intensity": a[:, 2],
        "angle_rad": np.deg2rad(a[:, 3]),
        "incidence_est_rad": np.zeros(n),
        "true_m": a[:, 0],
        "debiased_m": np.full(n, np.nan),
        "unit_id": np.full(n, int(unit_id)),
        "world_id": np.zeros(n, dtype=np.int32),
    }
    return AnnDataset(cols, [f"csv:{path.name}"], profile=profile, seed=None, mode="csv")
