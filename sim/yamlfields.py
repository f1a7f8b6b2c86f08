"""Strict readers of the fields of one YAML file: every error names the file and
the field path, e.g. ``worlds/x.yaml: walls[3].thickness: must be > 0``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.errors import SimInputError


def is_number(v: Any) -> bool:
    """True for an int or float (bool is not a number here)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


@dataclass(frozen=True)
class Fields:
    """Field readers for one file.

    Args:
        file: the file's name as the user gave it (it starts every message).
    """

    file: str

    def fail(self, where: str, msg: str) -> SimInputError:
        """The error for field `where` (empty: the whole file); raise it."""
        return SimInputError(f"{self.file}: {where}: {msg}" if where else f"{self.file}: {msg}")

    def mapping(self, obj: Any, where: str, required: tuple[str, ...], optional: tuple[str, ...]) -> dict:
        """`obj` as a mapping with all of `required` and nothing but `required + optional`.

        Raises:
            SimInputError: not a mapping, an unknown key or a missing one.
        """
        if not isinstance(obj, dict):
            raise self.fail(where, f"expected a mapping, got {type(obj).__name__}")
        for key in obj:
            if key not in required and key not in optional:
                allowed = ", ".join(required + optional)
                raise self.fail(f"{where}.{key}" if where else str(key), f"unknown key (allowed: {allowed})")
        for key in required:
            if key not in obj:
                raise self.fail(f"{where}.{key}" if where else key, "missing required field")
        return obj

    def number(self, v: Any, where: str, *, positive: bool = False, unit: bool = False) -> float:
        """A finite number; `positive`: > 0; `unit`: in [0, 1].

        Raises:
            SimInputError: not a number, not finite, or out of range.
        """
        if not is_number(v):
            raise self.fail(where, f"expected a number, got {type(v).__name__} {v!r}")
        x = float(v)
        if not math.isfinite(x):
            raise self.fail(where, f"must be finite, got {v!r}")
        if positive and not x > 0:
            raise self.fail(where, f"must be > 0, got {v!r}")
        if unit and not 0.0 <= x <= 1.0:
            raise self.fail(where, f"must be in [0, 1], got {v!r}")
        return x

    def vector(self, v: Any, where: str, n: int) -> np.ndarray:
        """A list of `n` finite numbers as float64 (n,).

        Raises:
            SimInputError: not a list of `n`, or an element is no finite number.
        """
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise self.fail(where, f"expected a list of {n} numbers, got {v!r}")
        return np.array([self.number(x, f"{where}[{i}]") for i, x in enumerate(v)], dtype=np.float64)

    def items(self, v: Any, where: str) -> list:
        """`v` itself where it is a list.

        Raises:
            SimInputError: not a list.
        """
        if not isinstance(v, list):
            raise self.fail(where, f"expected a list, got {type(v).__name__}")
        return v
