"""A nested state (dicts, lists, arrays, maps, snapshots) as a JSON tree plus named arrays.

For checkpoints that hold more than one filter: a run's pipeline keeps maps,
snapshots, finished robots' results and messages in flight. `pack` turns such
a tree into JSON-able values and an `{name: ndarray}` dict (saved with
`np.savez`), `unpack` turns them back. Why not pickle: loading a pickle runs
code from the file; here a file can hold nothing but numbers, strings and the
few types registered below, rebuilt through their own constructors.

Round trip: dicts (any hashable keys that pack, e.g. tuples of names), lists,
tuples, str, int (any size: generator states), float (NaN and inf too), bool,
None, numpy arrays (dtype and shape kept) and scalars (as Python numbers),
and the dataclasses in `_types()`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np


def _types() -> dict[str, type]:
    from cslam.maps import OccupancyMap
    from cslam.worker import SlamResult, Snapshot

    return {"OccupancyMap": OccupancyMap, "Snapshot": Snapshot, "SlamResult": SlamResult}


def pack(obj: Any, arrays: dict[str, np.ndarray], _memo: dict | None = None) -> Any:
    """The JSON-able form of `obj`; its arrays go into `arrays` under new names.

    An array or registered object met twice is stored once and comes back as one
    object (a map that is both a robot's latest and a message in flight stays
    one: the pipeline tells them apart by identity).

    Raises:
        TypeError: an object of a type that is not supported (named in the message).
    """
    memo = {} if _memo is None else _memo
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (int, float)):
        return obj
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        if id(obj) not in memo:
            memo[id(obj)] = (f"a{len(arrays)}", obj)  # the object kept alive: ids stay unique
            arrays[memo[id(obj)][0]] = obj
        return {"__nd__": memo[id(obj)][0]}
    if isinstance(obj, tuple):
        return {"__tuple__": [pack(v, arrays, memo) for v in obj]}
    if isinstance(obj, list):
        return [pack(v, arrays, memo) for v in obj]
    if isinstance(obj, dict):
        return {"__map__": [[pack(k, arrays, memo), pack(v, arrays, memo)] for k, v in obj.items()]}
    name = type(obj).__name__
    if dataclasses.is_dataclass(obj) and _types().get(name) is type(obj):
        if id(obj) in memo:
            return {"__ref__": memo[id(obj)][0]}
        ref = memo["n_objects"] = memo.get("n_objects", 0) + 1
        memo[id(obj)] = (ref, obj)
        return {"__dc__": name, "ref": ref, "fields": {f.name: pack(getattr(obj, f.name), arrays, memo)
                                                       for f in dataclasses.fields(obj)}}
    raise TypeError(f"pack: cannot store a {name}")


def unpack(tree: Any, arrays: dict[str, np.ndarray], _memo: dict | None = None) -> Any:
    """The object `pack` made `tree` from.

    Raises:
        ValueError: a tree `pack` cannot have made (an unknown type, a missing array).
    """
    memo = {} if _memo is None else _memo
    if isinstance(tree, list):
        return [unpack(v, arrays, memo) for v in tree]
    if not isinstance(tree, dict):
        return tree
    if "__nd__" in tree:
        return _fetch(arrays, tree["__nd__"], "array {!r} missing")
    if "__tuple__" in tree:
        return tuple(unpack(v, arrays, memo) for v in tree["__tuple__"])
    if "__map__" in tree:
        return {unpack(k, arrays, memo): unpack(v, arrays, memo) for k, v in tree["__map__"]}
    if "__ref__" in tree:
        return _fetch(memo, tree["__ref__"], "reference {!r} before its object")
    if "__dc__" in tree:
        cls = _types().get(tree["__dc__"])
        if cls is None:
            raise ValueError(f"unpack: unknown type {tree['__dc__']!r}")
        obj = cls(**{k: unpack(v, arrays, memo) for k, v in tree["fields"].items()})
        memo[tree["ref"]] = obj
        return obj
    raise ValueError(f"unpack: not a packed value: keys {sorted(tree)}")


def _fetch(store: dict, key: Any, problem: str) -> Any:
    """store[key], or a ValueError saying `problem` (formatted with the key)."""
    try:
        return store[key]
    except KeyError:
        raise ValueError("unpack: " + problem.format(key)) from None
