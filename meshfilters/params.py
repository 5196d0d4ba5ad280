"""Typed filter parameters.

One :class:`Param` declaration per parameter drives everything that touches it:
validation and coercion (:meth:`Param.validate`), command-line parsing
(:meth:`Param.parse_text`), reading and writing MeshLab ``<Param>`` elements
(:meth:`Param.to_mlx_attrs` / :meth:`Param.from_mlx_attrs`), ``meshfilters info``
(:meth:`Param.describe`) and the generated invalid-parameter tests
(:meth:`Param.invalid_examples`).

Every error reads the same way, after scikit-learn::

    The 'gamma' parameter of generate_relief_background_bspline must be a float in the range [0.0, inf). Got -1.0 instead.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ParameterError

KINDS = ("bool", "int", "float", "enum", "string", "points", "path")

_MLX_TYPE = {
    "bool": "RichBool",
    "int": "RichInt",
    "float": "RichFloat",
    "enum": "RichEnum",
    "string": "RichString",
    "points": "RichString",
    "path": "RichOpenFile",
}


def _fmt_num(x: float) -> str:
    if x == math.inf:
        return "inf"
    if x == -math.inf:
        return "-inf"
    return repr(float(x)) if isinstance(x, float) else str(x)


@dataclass(frozen=True)
class Param:
    """Declaration of one filter parameter.

    Parameters
    ----------
    name : str
        Python name (lower case, as pymeshlab's python API spells parameters).
    kind : {'bool', 'int', 'float', 'enum', 'string', 'points', 'path'}
        ``points`` is a list of 3-D points, written ``x y z; x y z; ...`` in text.
        ``path`` is an input file path; ``''`` means "none".
    default : object
        Default value (must itself be valid).
    description : str
        One sentence for ``info``, the README and the .mlx ``description``.
    low, high : float, optional
        Allowed closed/open range for numbers (see ``low_open`` / ``high_open``).
    choices : tuple of str, optional
        Allowed values of an enum.
    """

    name: str
    kind: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"Param kind must be one of {KINDS}, got {self.kind!r}")
        if self.kind == "enum" and not self.choices:
            raise ValueError(f"enum Param {self.name!r} needs choices")

    # ------------------------------------------------------------------ text
    def allowed(self) -> str:
        """What is allowed, in words (used in every error message)."""
        if self.kind == "bool":
            return "a bool"
        if self.kind in ("int", "float"):
            word = "an int" if self.kind == "int" else "a float"
            if self.low is None and self.high is None:
                return word
            lo = -math.inf if self.low is None else self.low
            hi = math.inf if self.high is None else self.high
            lb = "(" if (self.low_open or self.low is None) else "["
            rb = ")" if (self.high_open or self.high is None) else "]"
            return f"{word} in the range {lb}{_fmt_num(lo)}, {_fmt_num(hi)}{rb}"
        if self.kind == "enum":
            return "a str among {" + ", ".join(repr(c) for c in self.choices) + "}"
        if self.kind == "points":
            return "a list of 3-D points ('x y z; x y z; ...')"
        if self.kind == "path":
            return "a file path (or '' for none)"
        return "a str"

    def describe(self) -> str:
        return f"{self.name} : {self.kind} = {self.default!r}  -- {self.allowed()}. {self.description}"

    def _error(self, filter_name: str, value: Any) -> ParameterError:
        shown = value if not isinstance(value, np.ndarray) else value.tolist()
        return ParameterError(
            f"The '{self.name}' parameter of {filter_name} must be {self.allowed()}. Got {shown!r} instead."
        )

    # ------------------------------------------------------------ validation
    def validate(self, filter_name: str, value: Any) -> Any:
        """Return ``value`` coerced to this parameter's type, or raise ParameterError."""
        k = self.kind
        if k == "bool":
            if isinstance(value, (bool, np.bool_)):
                return bool(value)
            raise self._error(filter_name, value)
        if k in ("int", "float"):
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
                raise self._error(filter_name, value)
            if k == "int":
                if isinstance(value, numbers.Integral):
                    v = int(value)
                elif float(value).is_integer():
                    v = int(value)
                else:
                    raise self._error(filter_name, value)
            else:
                v = float(value)
                if math.isnan(v):
                    raise self._error(filter_name, value)
            if self.low is not None and (v < self.low or (self.low_open and v == self.low)):
                raise self._error(filter_name, value)
            if self.high is not None and (v > self.high or (self.high_open and v == self.high)):
                raise self._error(filter_name, value)
            return v
        if k == "enum":
            if isinstance(value, str) and value in self.choices:
                return value
            raise self._error(filter_name, value)
        if k == "points":
            if isinstance(value, str):
                try:
                    return self.parse_text(filter_name, value)
                except ParameterError:
                    raise
            try:
                arr = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                raise self._error(filter_name, value) from None
            if arr.size == 0:
                return np.zeros((0, 3))
            if arr.ndim != 2 or arr.shape[1] != 3 or not np.all(np.isfinite(arr)):
                raise self._error(filter_name, value)
            return arr.copy()
        if k in ("string", "path"):
            if isinstance(value, str):
                return value
            try:
                import os

                if isinstance(value, os.PathLike):
                    return os.fspath(value)
            except TypeError:
                pass
            raise self._error(filter_name, value)
        raise AssertionError(k)  # unreachable: kinds checked in __post_init__

    def parse_text(self, filter_name: str, text: str) -> Any:
        """Parse a value written as text (CLI ``--set``, .mlx ``value``), then validate it."""
        k = self.kind
        t = text.strip()
        if k == "bool":
            low = t.lower()
            if low in ("true", "1", "yes", "on"):
                return True
            if low in ("false", "0", "no", "off"):
                return False
            raise self._error(filter_name, text)
        if k in ("int", "float"):
            try:
                v = float(t) if k == "float" else (int(t) if t.lstrip("+-").isdigit() else float(t))
            except ValueError:
                raise self._error(filter_name, text) from None
            return self.validate(filter_name, v)
        if k == "enum":
            if t in self.choices:
                return t
            if t.isdigit() and int(t) < len(self.choices):  # MeshLab stores the index
                return self.choices[int(t)]
            raise self._error(filter_name, text)
        if k == "points":
            if not t:
                return np.zeros((0, 3))
            rows = [r for r in t.replace("\n", ";").split(";") if r.strip()]
            try:
                arr = np.array([[float(x) for x in r.replace(",", " ").split()] for r in rows])
            except ValueError:
                raise self._error(filter_name, text) from None
            if arr.ndim != 2 or arr.shape[1] != 3 or not np.all(np.isfinite(arr)):
                raise self._error(filter_name, text)
            return arr
        return self.validate(filter_name, text)

    def to_text(self, value: Any) -> str:
        """Inverse of :meth:`parse_text`."""
        if self.kind == "bool":
            return "true" if value else "false"
        if self.kind == "float":
            return repr(float(value))
        if self.kind == "points":
            if isinstance(value, str):
                value = self.parse_text("to_text", value)
            arr = np.asarray(value, dtype=float).reshape(-1, 3)
            return "; ".join(" ".join(repr(float(x)) for x in row) for row in arr)
        return str(value)

    # ------------------------------------------------------------------ .mlx
    def to_mlx_attrs(self, value: Any) -> dict[str, str]:
        """Attributes of a MeshLab ``<Param>`` element holding ``value``."""
        attrs = {
            "name": self.name,
            "type": _MLX_TYPE[self.kind],
            "description": self.name.replace("_", " "),
            "tooltip": self.description,
        }
        if self.kind == "enum":
            attrs["value"] = str(self.choices.index(value))
            attrs["enum_cardinality"] = str(len(self.choices))
            for i, c in enumerate(self.choices):
                attrs[f"enum_val{i}"] = c
        else:
            attrs["value"] = self.to_text(value)
        return attrs

    def from_mlx_attrs(self, filter_name: str, attrs: dict[str, str]) -> Any:
        if "value" not in attrs:
            raise ParameterError(f"The '{self.name}' parameter of {filter_name} has no value attribute in the script.")
        return self.parse_text(filter_name, attrs["value"])

    # ---------------------------------------------------------------- tests
    def invalid_examples(self) -> list[Any]:
        """Values this parameter must refuse (drives the generated tests)."""
        wrong_type = {"bool": ["yes", 1], "int": ["3", 2.5, True], "float": ["x", None, True],
                      "enum": [3, "no-such-choice"], "string": [3, None], "points": [[1.0, 2.0], "1 2"],
                      "path": [3, None]}[self.kind]
        out = list(wrong_type)
        if self.kind in ("int", "float"):
            if self.low is not None:
                out.append(self.low - 1 if self.kind == "int" else self.low - max(1.0, abs(self.low)))
                if self.low_open:
                    out.append(self.low)
            if self.high is not None:
                out.append(self.high + 1 if self.kind == "int" else self.high + max(1.0, abs(self.high)))
                if self.high_open:
                    out.append(self.high)
        return out
