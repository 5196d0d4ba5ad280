"""Typed filter parameters.

One :class:`Param` declaration per parameter drives everything that touches it:
validation and coercion (:meth:`Param.validate`), command-line parsing
(:meth:`Param.parse_text`), reading and writing MeshLab ``<Param>`` elements
(:meth:`Param.to_mlx_attrs` / :meth:`Param.from_mlx_attrs`), ``meshfilters info``
(:meth:`Param.describe`) and the generated invalid-parameter tests
(:meth:`Param.invalid_examples`).  :func:`mlx_param` gives the same declaration for a
``<Param>`` of a MeshLab built-in read from a script, from its Rich type.

Every error reads the same way, after scikit-learn::

    The 'gamma' parameter of generate_relief_background_bspline must be a float in the range [0.0, inf). Got -1.0 instead.
"""
from __future__ import annotations

import math
import numbers
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ParameterError

KINDS = ("bool", "int", "float", "enum", "string", "points", "path")

# kind -> the MeshLab Param type our filters' Params are written with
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
    allowed_words: str = ""  # what is allowed, when the words made from kind and range say it badly

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"Param kind must be one of {KINDS}, got {self.kind!r}")
        if self.kind == "enum" and not self.choices:
            raise ValueError(f"enum Param {self.name!r} needs choices")

    # ------------------------------------------------------------------ text
    def allowed(self) -> str:
        """What is allowed, in words (used in every error message)."""
        if self.allowed_words:
            return self.allowed_words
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

    def check(self, filter_name: str, value: Any) -> Any:
        """:meth:`parse_text` for a str (command line, script), else :meth:`validate`."""
        return self.parse_text(filter_name, value) if isinstance(value, str) else self.validate(filter_name, value)

    # ------------------------------------------------------------ validation
    def validate(self, filter_name: str, value: Any) -> Any:
        """Return ``value`` coerced to this parameter's type, or raise ParameterError."""
        k = self.kind
        if k in ("int", "float"):
            return self._validate_number(filter_name, value)
        if k == "points":
            return self._validate_points(filter_name, value)
        if k == "bool" and isinstance(value, (bool, np.bool_)):
            return bool(value)
        if k == "enum" and isinstance(value, str) and value in self.choices:
            return value
        if k in ("string", "path") and isinstance(value, (str, os.PathLike)):
            try:
                return os.fspath(value)
            except TypeError:  # a PathLike whose __fspath__ returns neither str nor bytes
                pass
        raise self._error(filter_name, value)

    def _validate_number(self, filter_name: str, value: Any) -> int | float:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
            raise self._error(filter_name, value)
        if self.kind == "int":
            if not (isinstance(value, numbers.Integral) or float(value).is_integer()):
                raise self._error(filter_name, value)
            v: int | float = int(value)
        else:
            v = float(value)
            if math.isnan(v):
                raise self._error(filter_name, value)
        if self.low is not None and (v < self.low or (self.low_open and v == self.low)):
            raise self._error(filter_name, value)
        if self.high is not None and (v > self.high or (self.high_open and v == self.high)):
            raise self._error(filter_name, value)
        return v

    def _validate_points(self, filter_name: str, value: Any) -> np.ndarray:
        if isinstance(value, str):
            return self.parse_text(filter_name, value)
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise self._error(filter_name, value) from None
        if arr.size == 0:
            return np.zeros((0, 3))
        if arr.ndim != 2 or arr.shape[1] != 3 or not np.all(np.isfinite(arr)):
            raise self._error(filter_name, value)
        return arr.copy()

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
    def to_mlx_value(self, value: Any) -> str:
        """The ``value`` attribute of a MeshLab ``<Param>``: :meth:`to_text`, but an enum
        is stored as the index of its choice."""
        return str(self.choices.index(value)) if self.kind == "enum" else self.to_text(value)

    def to_mlx_attrs(self, value: Any) -> dict[str, str]:
        """Attributes of a MeshLab ``<Param>`` element holding ``value``."""
        attrs = {
            "name": self.name,
            "type": _MLX_TYPE[self.kind],
            "description": self.name.replace("_", " "),
            "tooltip": self.description,
            "value": self.to_mlx_value(value),
        }
        if self.kind == "enum":
            attrs["enum_cardinality"] = str(len(self.choices))
            for i, c in enumerate(self.choices):
                attrs[f"enum_val{i}"] = c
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


# ---------------------------------------------------------------- MeshLab's Params
def _finite(attrs: dict[str, str]) -> dict[str, Any]:
    return {"low": -math.inf, "high": math.inf, "low_open": True, "high_open": True,
            "allowed_words": "a finite float"}


def _min_max(attrs: dict[str, str]) -> dict[str, Any]:
    try:
        return {"low": float(attrs["min"]), "high": float(attrs["max"])}
    except (KeyError, ValueError):
        return _finite(attrs)


def _mesh_index(attrs: dict[str, str]) -> dict[str, Any]:
    return {"low": 0}


def _enum_values(attrs: dict[str, str]) -> dict[str, Any]:
    try:
        count = int(attrs.get("enum_cardinality", "0"))
    except ValueError:
        count = 0
    return {"choices": tuple(attrs.get(f"enum_val{i}", "") for i in range(count))}


def _length(attrs: dict[str, str]) -> dict[str, Any]:
    return dict(_finite(attrs),
                allowed_words="a length (a float, pymeshlab.PureValue, pymeshlab.PercentageValue or 'P%')")


# MeshLab <Param type> -> (our kind, the declaration's range or choices from the Param's attributes)
RICH_TYPES = {
    "RichBool": ("bool", None),
    "RichInt": ("int", None),
    "RichMesh": ("int", _mesh_index),            # a layer index
    "RichFloat": ("float", _finite),
    "RichDynamicFloat": ("float", _min_max),     # a slider: min and max attributes
    "RichAbsPerc": ("float", _length),           # stored absolute; a percentage is the runner's business
    "RichEnum": ("enum", _enum_values),          # value is the index of enum_val0, enum_val1, ...
    "RichString": ("string", None),
    "RichOpenFile": ("path", None),
    "RichSaveFile": ("path", None),
    "RichFileOpen": ("path", None),
    "RichFileSave": ("path", None),
}


def mlx_param(attrs: dict[str, str]) -> Param | None:
    """The declaration of a MeshLab built-in's ``<Param>`` (its name, Rich type, range or
    choices), or None for types with no kind here (RichColor, RichPosition, RichMatrix44f,
    ..., an enum without values)."""
    kind, bounds = RICH_TYPES.get(attrs.get("type", ""), (None, None))
    if kind is None:
        return None
    extra = bounds(attrs) if bounds is not None else {}
    if kind == "enum" and not extra["choices"]:
        return None
    return Param(attrs["name"], kind, None, "", **extra)


def numbers_from_text(text: str, count: int, what: str, form: str) -> np.ndarray:
    """``count`` finite numbers written with commas or spaces between them
    (a command-line vector, a 'u v' parameter), or a ParameterError saying
    ``what`` must be ``form``."""
    try:
        v = np.array([float(w) for w in text.replace(",", " ").split()])
    except ValueError:
        v = np.zeros(0)
    if v.shape != (count,) or not np.all(np.isfinite(v)):
        raise ParameterError(f"{what} must be {form}; got '{text}'")
    return v
