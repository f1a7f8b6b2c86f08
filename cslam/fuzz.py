"""Bounded-time fuzzing of the input parsers: CARMEN logs, world YAML, map_server maps.

Each target takes raw bytes, writes them where its parser expects a file and
calls the parser. The documented errors (`cslam.errors.InputError`,
`sim.errors.SimInputError`) are the expected answer to bad input; anything else
is a finding: another exception, an input that takes longer than the per-input
limit, or a parse that succeeds but breaks the parser's own promises (e.g.
timestamps that do not increase, a non-finite pose). Each finding is saved
with its input and traceback, once per distinct (exception, place).

Targets: `carmen` (`cslam.io.logs.read_log`, strict and with skip_bad),
`tum` (`cslam.io.tum.read_tum`), `relations` (`cslam.relations.load_relations`),
`world` (`sim.worlds.load_world` on mutations of the shipped worlds/*.yaml and
of a map_server YAML), `world-pgm` (`load_world` on a map_server YAML whose PGM
is mutated), `mapserver` (`cslam.io.mapserver.load_map`, YAML or PGM mutated).

Engines: `mutate` (default; a seeded mutation fuzzer over the seed corpus: byte
flips, insertions, deletions, token swaps for YAML/number edge cases, line
shuffles, splices; deterministic for a given --seed) or `atheris` (libFuzzer,
coverage-guided, when the atheris package is installed; stops at its first
finding).

    python -m cslam.fuzz carmen --seconds 60 --out runs/fuzz [--engine mutate|atheris]
    python -m cslam.fuzz world --reproduce runs/fuzz/world-1.input

`scripts/fuzz.sh [SECONDS]` runs every target; docs/reliability.md lists what
the runs found and how each finding was fixed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import resource
import signal
import sys
import tempfile
import time
import traceback
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
PER_INPUT_LIMIT_S = 10.0
MEMORY_LIMIT_BYTES = 3 << 30  # a mutated world must not take the machine down with it


class Slow(Exception):
    """An input ran past the per-input time limit."""


class Broken(Exception):
    """A parse succeeded but its result breaks the parser's own promises."""


# ---------------------------------------------------------------- targets


@dataclass
class Target:
    """One parser under test.

    Attributes:
        name: the target's name on the command line.
        run: (input bytes, scratch folder) -> None; raises the expected error or a finding.
        seeds: the seed corpus.
        expected: exception types that are the documented answer to bad input.
    """

    name: str
    run: Callable[[bytes, Path], None]
    seeds: list[bytes]
    expected: tuple[type[BaseException], ...]


def _carmen_seeds() -> list[bytes]:
    aces = (REPO / "tests" / "data" / "aces_head300.clf").read_bytes().splitlines(keepends=True)
    head = b"".join(aces[:24])
    rl = (b"PARAM robot_front_laser_max 50.0 nohost 0\n"
          b"ODOM 1.0 2.0 0.5 0.1 0.0 0.0 10.0 nohost 10.0\n"
          b"ROBOTLASER1 0 -1.5708 3.1416 0.7854 50.0 0.01 0 5 1.0 2.0 3.0 4.0 50.0 0 "
          b"0.1 0.0 0.5 1.0 2.0 0.5 0.1 0.0 0.3 0.3 0.0 10.1 nohost 10.1\n"
          b"ROBOTLASER1 0 -1.5708 3.1416 0.7854 50.0 0.01 0 5 1.5 2.5 3.5 4.5 50.0 2 7 8 "
          b"0.2 0.0 0.5 1.1 2.0 0.5 0.1 0.0 0.3 0.3 0.0 10.2 nohost 10.2\n")
    fl = (b"PARAM laser_front_laser_resolution 1.0 nohost 0\n"
          b"FLASER 3 1.0 2.0 3.0 0.0 0.0 0.0 0.0 0.0 0.0 5.0 host 5.0\n"
          b"RLASER 3 1.0 2.0 3.0 0.0 0.0 3.1 0.0 0.0 0.0 5.0 host 5.0\n"
          b"FLASER 3 1.5 2.5 81.91 0.1 0.0 0.0 0.1 0.0 0.0 5.2 host 5.2\n")
    return [head, rl, fl]


def _check_log(data) -> None:
    t = data.timestamps
    if len(data.readings) == 0:
        raise Broken("read_log returned no readings")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise Broken("reading timestamps are not finite and increasing")
    if data.ranges.shape != (len(data.readings), data.spec.n_beams):
        raise Broken(f"ranges shape {data.ranges.shape} does not match the spec's {data.spec.n_beams} beams")
    odom = data.odom_poses
    if not np.all(np.isfinite(odom)) or np.any(np.abs(odom[:, 2]) > np.pi):
        raise Broken("odometry poses are not finite with yaw in [-pi, pi]")
    if not (np.isfinite(data.spec.max_range_m) and data.spec.max_range_m > 0):
        raise Broken(f"max_range_m {data.spec.max_range_m} is not finite and positive")
    if not all(np.isfinite(data.spec.laser_offset)):
        raise Broken("laser offset is not finite")


def _run_carmen(blob: bytes, work: Path) -> None:
    from cslam.io.logs import read_log

    path = work / "fuzz.clf"
    path.write_bytes(blob)
    strict_ok = None
    try:
        strict_ok = read_log(path)
        _check_log(strict_ok)
    finally:
        # whatever the strict reader said, the lenient one must also keep its promises
        lenient = read_log(path, skip_bad=True)
        _check_log(lenient)
        if strict_ok is not None and (lenient.skipped_lines or len(lenient.readings) != len(strict_ok.readings)):
            raise Broken("skip_bad skipped lines that the strict reader accepted")


_PGM = b"P5\n6 5\n255\n" + bytes([254] * 6 + [0, 254, 254, 254, 254, 0] * 3 + [254] * 6)
_PGM_ASCII = b"P2\n6 5\n255\n" + b" ".join(b"%d" % v for v in _PGM[11:]) + b"\n"
_MAP_YAML = b"image: m.pgm\nresolution: 0.5\norigin: [-1.0, -1.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"


def _world_seeds() -> list[bytes]:
    seeds = [p.read_bytes() for p in sorted((REPO / "worlds").glob("*.yaml"))]
    return seeds + [_MAP_YAML]


def _check_world(spec) -> None:
    for b in spec.boxes:
        if not (np.all(np.isfinite([b.x, b.y, b.sx, b.sy, b.yaw, b.height])) and b.sx > 0 and b.sy > 0):
            raise Broken(f"box {b} has a non-finite or non-positive size")
    for c in spec.cylinders:
        if not (np.all(np.isfinite([c.x, c.y, c.radius])) and c.radius > 0):
            raise Broken(f"cylinder {c} is not finite with a positive radius")
    if len(spec.routes) != len(spec.spawns):
        raise Broken(f"{len(spec.routes)} routes for {len(spec.spawns)} spawns")
    for pose, route in zip(spec.spawns, spec.routes):
        if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(route))):
            raise Broken("a spawn or route is not finite")


def _run_world(blob: bytes, work: Path) -> None:
    from sim.worlds import load_world

    (work / "m.pgm").write_bytes(_PGM)
    path = work / "fuzz.yaml"
    path.write_bytes(blob)
    _check_world(load_world(path))


def _run_world_pgm(blob: bytes, work: Path) -> None:
    from sim.worlds import load_world

    (work / "m.pgm").write_bytes(blob)
    path = work / "fuzz.yaml"
    path.write_bytes(_MAP_YAML)
    _check_world(load_world(path))


def _run_mapserver(blob: bytes, work: Path) -> None:
    from cslam.io.mapserver import load_map

    which, body = (blob[0] & 1, blob[1:]) if blob else (0, b"")
    (work / "m.pgm").write_bytes(body if which else _PGM)
    path = work / "fuzz.yaml"
    path.write_bytes(_MAP_YAML if which else body)
    grid = load_map(path)
    if grid.log_odds.size == 0 or not np.all(np.isfinite(grid.log_odds)):
        raise Broken("load_map returned an empty or non-finite grid")


def _tum_seeds() -> list[bytes]:
    return [b"# timestamp tx ty tz qx qy qz qw\n"
            b"1.000000 0.5 -0.25 0 0 0 0.0998334 0.9950042\n"
            b"1.100000 0.6 -0.20 0 0 0 -0.7071068 0.7071068\n"
            b"1.200000 0.7 -0.10 0.1 0.01 0.02 0.99 0.1\n"]


def _run_tum(blob: bytes, work: Path) -> None:
    from cslam.io.tum import read_tum

    path = work / "fuzz.tum"
    path.write_bytes(blob)
    t, poses = read_tum(path)
    if t.size == 0 or not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0) and np.all(np.isfinite(poses))):
        raise Broken("read_tum returned non-finite values or timestamps that do not increase")
    if np.any(poses[:, 2] < -np.pi) or np.any(poses[:, 2] >= np.pi):
        raise Broken("read_tum returned a yaw outside [-pi, pi)")


def _run_relations(blob: bytes, work: Path) -> None:
    from cslam.relations import load_relations

    path = work / "fuzz.relations"
    path.write_bytes(blob)
    rel = load_relations(path)
    if len(rel) == 0 or not (np.all(np.isfinite(rel.t1)) and np.all(np.isfinite(rel.t2))
                             and np.all(np.isfinite(rel.delta))):
        raise Broken("load_relations returned no or non-finite relations")


def targets() -> dict[str, Target]:
    """Every fuzz target, by name (imports the parsers lazily)."""
    from cslam.errors import InputError

    try:
        from sim.errors import SimInputError
    except ImportError:  # sim absent: only the cslam targets can run
        SimInputError = InputError  # noqa: N806
    return {
        "carmen": Target("carmen", _run_carmen, _carmen_seeds(), (InputError,)),
        "world": Target("world", _run_world, _world_seeds(), (SimInputError,)),
        "world-pgm": Target("world-pgm", _run_world_pgm, [_PGM, _PGM_ASCII], (SimInputError,)),
        "tum": Target("tum", _run_tum, _tum_seeds(), (InputError,)),
        "relations": Target("relations", _run_relations,
                            [b"".join((REPO / "tests" / "data" / "aces_head300.relations").read_bytes()
                                      .splitlines(keepends=True)[:12])], (InputError,)),
        "mapserver": Target("mapserver", _run_mapserver, [b"\x00" + _MAP_YAML, b"\x01" + _PGM, b"\x01" + _PGM_ASCII],
                            (InputError,)),
    }


# ---------------------------------------------------------------- the mutation engine

_INTERESTING = [
    b"0", b"-1", b"-0", b"1", b"nan", b"NaN", b".nan", b"inf", b"-inf", b".inf", b"1e309", b"-1e309", b"1e-320",
    b"99999999999999999999", b"1e9", b"-1e9", b"0.0001", b"3.5", b"2_0", b"0x10", b"\xd9\xa2", b"", b"[]", b"{}",
    b"[1, 2]", b"[[0, 0]]", b"null", b"~", b"true", b"false", b"yes", b"'", b'"', b"\x00", b"\xff\xfe", b"[[[[[[",
    b"{{{{", b"&a [1, 2]", b"*a", b"<<: *a", b"!!binary aGk=", b"!!python/object/apply:os.getcwd []", b"? ",
    b": ", b"- ", b"\n", b"\r", b"\t", b"#", b"P5", b"P2", b"65536", b"4294967296", b"-2147483649",
    b"[" * 3000, b"{a: " * 1500, b"- " * 2000,  # deep nesting: a recursive parser's stack
]
_TOKEN = re.compile(rb"[^\s,\[\]{}:]+")


def mutate(blob: bytes, rng: np.random.Generator, corpus: list[bytes]) -> bytes:
    """One to four random edits of `blob` (bytes, tokens, lines or a splice)."""
    data = bytearray(blob)
    for _ in range(int(rng.integers(1, 5))):
        op = int(rng.integers(0, 11))
        n = len(data)
        if op == 0 and n:  # flip a bit
            data[int(rng.integers(n))] ^= 1 << int(rng.integers(8))
        elif op == 1:  # insert random bytes
            pos = int(rng.integers(n + 1))
            data[pos:pos] = rng.integers(0, 256, size=int(rng.integers(1, 4)), dtype=np.uint8).tobytes()
        elif op == 2 and n:  # delete a run
            a = int(rng.integers(n))
            del data[a:a + int(rng.integers(1, 16))]
        elif op == 3 and n:  # duplicate a run
            a = int(rng.integers(n))
            data[a:a] = data[a:a + int(rng.integers(1, 64))]
        elif op == 4 and n:  # truncate
            del data[int(rng.integers(n)):]
        elif op in (5, 6):  # replace a token with an edge case
            spans = [m.span() for m in _TOKEN.finditer(bytes(data))]
            if spans:
                a, b = spans[int(rng.integers(len(spans)))]
                data[a:b] = _INTERESTING[int(rng.integers(len(_INTERESTING)))]
        elif op == 7:  # insert an edge case anywhere
            pos = int(rng.integers(n + 1))
            data[pos:pos] = _INTERESTING[int(rng.integers(len(_INTERESTING)))]
        elif op in (8, 9):  # delete, duplicate or swap lines
            lines = bytes(data).split(b"\n")
            if len(lines) > 1:
                i, j = (int(v) for v in rng.integers(len(lines), size=2))
                kind = int(rng.integers(3))
                if kind == 0:
                    del lines[i]
                elif kind == 1:
                    lines.insert(j, lines[i])
                else:
                    lines[i], lines[j] = lines[j], lines[i]
                data = bytearray(b"\n".join(lines))
        else:  # splice with another corpus entry
            other = corpus[int(rng.integers(len(corpus)))]
            a, b = int(rng.integers(n + 1)), int(rng.integers(len(other) + 1))
            data = data[:a] + other[b:]
    return bytes(data)


def _alarm(_signum, _frame):
    raise Slow(f"input took more than {PER_INPUT_LIMIT_S:.0f} s")


def _signature(exc: BaseException) -> str:
    """Exception type and the innermost frame inside this repository."""
    frames = [f for f in traceback.extract_tb(exc.__traceback__)
              if f.filename.startswith(str(REPO)) and "site-packages" not in f.filename]
    where = f"{Path(frames[-1].filename).relative_to(REPO)}:{frames[-1].lineno}" if frames else "?"
    return f"{type(exc).__name__} at {where}"


def run_one_input(target: Target, blob: bytes, work: Path) -> str | BaseException:
    """Run one input: "parsed", "rejected" (an expected error) or the unexpected exception."""
    signal.setitimer(signal.ITIMER_REAL, PER_INPUT_LIMIT_S)
    try:
        with warnings.catch_warnings():
            # numpy's overflow / invalid-value warnings mark an edge case nobody decided on
            warnings.simplefilter("error", RuntimeWarning)
            target.run(blob, work)
    except target.expected:
        return "rejected"
    except Exception as exc:  # everything else (Slow and Broken included) is a finding
        return exc
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
    return "parsed"


def fuzz_mutate(target: Target, seconds: float, out: Path, seed: int = 0) -> dict:
    """Run the mutation engine on `target` for `seconds`; findings go to `out`.

    Returns:
        {"target", "engine", "seconds", "execs", "parsed", "rejected", "findings": [...]}.
    """
    rng = np.random.default_rng(seed)
    corpus = list(target.seeds)
    findings: dict[str, dict] = {}
    counts = {"parsed": 0, "rejected": 0}
    execs = 0
    previous = signal.signal(signal.SIGALRM, _alarm)
    try:
        with tempfile.TemporaryDirectory(prefix=f"cslam_fuzz_{target.name}_") as tmp:
            work = Path(tmp)
            for blob in corpus:  # the seeds themselves must parse
                result = run_one_input(target, blob, work)
                if result != "parsed":
                    _record(findings, target, blob, result if isinstance(result, BaseException)
                            else Broken("a seed input is rejected"), out)
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                blob = mutate(corpus[int(rng.integers(len(corpus)))], rng, corpus)
                execs += 1
                result = run_one_input(target, blob, work)
                if isinstance(result, BaseException):
                    _record(findings, target, blob, result, out)
                else:
                    counts[result] += 1
    finally:
        signal.signal(signal.SIGALRM, previous)
    return {"target": target.name, "engine": "mutate", "seconds": seconds, "execs": execs, **counts,
            "findings": list(findings.values())}


def _record(findings: dict, target: Target, blob: bytes, exc: BaseException, out: Path) -> None:
    sig = _signature(exc)
    if sig in findings:
        findings[sig]["count"] += 1
        if len(blob) < findings[sig]["input_bytes"]:  # keep the smallest example
            Path(findings[sig]["input"]).write_bytes(blob)
            findings[sig]["input_bytes"] = len(blob)
        return
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{target.name}-{hashlib.sha1(sig.encode()).hexdigest()[:8]}"
    (out / f"{stem}.input").write_bytes(blob)
    tb = "".join(traceback.format_exception(exc))
    (out / f"{stem}.txt").write_text(f"{sig}\n\n{tb}")
    findings[sig] = {"signature": sig, "message": str(exc).splitlines()[0][:300] if str(exc) else "",
                     "input": str(out / f"{stem}.input"), "input_bytes": len(blob), "count": 1}


# ---------------------------------------------------------------- atheris (libFuzzer)


def fuzz_atheris(name: str, seconds: float, out: Path) -> int:
    """Run libFuzzer via atheris on one target; never returns (libFuzzer exits).

    Stops at the first finding, writing it to `out/crash-*` (or `timeout-*`).
    """
    import atheris

    # third-party modules first, uninstrumented: only our parsers need coverage feedback.
    # sim's world modules hold numba kernels, which instrumented bytecode breaks, so
    # the world targets run uninstrumented (libFuzzer then mutates without feedback).
    for dep in ("yaml", "numba", "scipy.ndimage", "cv2", "sim.worlds"):
        try:
            __import__(dep)
        except ImportError:
            pass
    with atheris.instrument_imports():
        import cslam.io.carmen  # noqa: F401
        import cslam.io.logs  # noqa: F401
        import cslam.io.mapserver  # noqa: F401
    target = targets()[name]
    out.mkdir(parents=True, exist_ok=True)
    corpus_dir = out / f"corpus-{name}"  # kept: the next run starts from what this one learnt
    corpus_dir.mkdir(exist_ok=True)
    for k, blob in enumerate(target.seeds):
        (corpus_dir / f"seed{k}").write_bytes(blob)
    work = Path(tempfile.mkdtemp(prefix=f"cslam_fuzz_{name}_"))

    def one_input(blob: bytes) -> None:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error", RuntimeWarning)
                target.run(blob, work)
        except target.expected:
            pass

    atheris.Setup([sys.argv[0], f"-max_total_time={int(seconds)}", f"-timeout={int(PER_INPUT_LIMIT_S)}",
                   "-rss_limit_mb=3072", f"-artifact_prefix={out}/{name}-", "-print_final_stats=1",
                   str(corpus_dir)], one_input)
    atheris.Fuzz()
    return 0


# ---------------------------------------------------------------- command line


def main(argv: list[str] | None = None) -> int:
    """`python -m cslam.fuzz TARGET ...`: exit 0 when nothing was found, 1 when something was."""
    p = argparse.ArgumentParser(prog="python -m cslam.fuzz", description=__doc__.splitlines()[0])
    p.add_argument("target", choices=["carmen", "world", "world-pgm", "mapserver", "tum", "relations"])
    p.add_argument("--seconds", type=float, default=60.0, help="time budget of this target")
    p.add_argument("--out", type=Path, default=Path("runs/fuzz"), help="findings folder")
    p.add_argument("--engine", choices=["mutate", "atheris"], default="mutate")
    p.add_argument("--seed", type=int, default=0, help="seed of the mutation engine")
    p.add_argument("--reproduce", type=Path, default=None, help="run one saved input and print what happens")
    args = p.parse_args(argv)
    if args.seconds <= 0:
        p.error("--seconds must be > 0")
    # a mutated world can ask for a huge raster: fail with MemoryError, not take the machine down
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    if hard == resource.RLIM_INFINITY or hard > MEMORY_LIMIT_BYTES:
        resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_BYTES, hard))
    if args.engine == "atheris":
        return fuzz_atheris(args.target, args.seconds, args.out)
    target = targets()[args.target]
    if args.reproduce is not None:
        signal.signal(signal.SIGALRM, _alarm)
        with tempfile.TemporaryDirectory() as tmp:
            result = run_one_input(target, args.reproduce.read_bytes(), Path(tmp))
        if isinstance(result, BaseException):
            traceback.print_exception(result)
            return 1
        print(f"{args.reproduce}: {result}")
        return 0
    report = fuzz_mutate(target, args.seconds, args.out, seed=args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"{target.name}.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"{target.name}: {report['execs']} inputs in {args.seconds:.0f} s ({report['parsed']} parsed, "
          f"{report['rejected']} rejected with the documented error), {len(report['findings'])} finding(s)")
    for f in report["findings"]:
        print(f"  {f['signature']} x{f['count']}: {f['message']}  -> {f['input']}")
    return 1 if report["findings"] else 0


if __name__ == "__main__":
    sys.exit(main())
