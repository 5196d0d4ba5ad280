"""The filter registry: one declaration per filter.

A filter is declared with :func:`register`::

    @register(
        name="compute_scalar_by_planarity_per_vertex",
        display_name="Relief: Per Vertex Planarity",
        description="...",
        params=(Param("rings", "int", 2, "...", low=1, high=10),),
        returns=("min", "max"),
    )
    def _planarity(ms, rings):
        ...
        return {"min": ..., "max": ...}

The declaration is the single source for validation, the CLI, .mlx reading and
writing, ``meshfilters info`` and the generated parameter tests.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

from .errors import MeshfiltersError, ParameterError, UnknownFilterError, did_you_mean
from .params import Param


@dataclass(frozen=True)
class FilterSpec:
    name: str
    display_name: str
    description: str
    params: tuple[Param, ...]
    returns: tuple[str, ...]
    func: Callable[..., dict]

    def param(self, name: str) -> Param:
        for p in self.params:
            if p.name == name:
                return p
        raise unknown_parameter(self.name, name, [p.name for p in self.params])

    def defaults(self) -> dict[str, Any]:
        return {p.name: p.default for p in self.params}

    def resolve(self, params: dict[str, Any]) -> dict[str, Any]:
        """Defaults updated with ``params``, every value validated and coerced."""
        out = self.defaults()
        for key, value in params.items():
            p = self.param(key)
            out[key] = p.validate(self.name, value)
        return out

    def describe(self) -> str:
        lines = [f"{self.name}  [{self.display_name}]", "", self.description, "", "Parameters:"]
        if not self.params:
            lines.append("    (none)")
        for p in self.params:
            lines.append(f"    {p.name} : {p.kind} = {p.default!r}")
            lines.append(f"        {p.allowed()}. {p.description}")
        lines += ["", "Returns a dict with keys: " + (", ".join(self.returns) or "(none)")]
        return "\n".join(lines)

    def __call__(self, ms, **params) -> dict:
        values = self.resolve(params)
        result = self.func(ms, **values)
        if not isinstance(result, dict):  # a programming error in a filter, not user input
            raise TypeError(f"{self.name} returned {type(result).__name__}, expected dict")
        missing = [k for k in self.returns if k not in result]
        if missing:
            raise TypeError(f"{self.name} did not return the declared keys {missing}")
        return result


# parameter names are short: a looser match than for filter names still finds the typos
PARAM_HINT_CUTOFF = 0.5


def unknown_parameter(filter_name: str, name: str, names: Sequence[str], compared: str | None = None
                      ) -> ParameterError:
    """The error for a parameter ``name`` that filter ``filter_name`` (ours or a built-in)
    does not have; ``compared`` is the form of ``name`` matched against ``names``."""
    hint = did_you_mean(name if compared is None else compared, names, cutoff=PARAM_HINT_CUTOFF)
    return ParameterError(
        f"{filter_name} has no parameter '{name}'.{hint} Its parameters are: {', '.join(names) or '(none)'}."
    )


_REGISTRY: dict[str, FilterSpec] = {}
_BY_DISPLAY: dict[str, str] = {}


def register(*, name: str, display_name: str, description: str, params=(), returns=()):
    """Decorator declaring a filter; see the module docstring."""

    def deco(func):
        if name in _REGISTRY or display_name in _BY_DISPLAY:
            raise RuntimeError(f"filter {name!r} / {display_name!r} registered twice")
        for p in params:
            p.validate(name, p.default)  # defaults must be valid
        spec = FilterSpec(name, display_name, description, tuple(params), tuple(returns), func)
        _REGISTRY[name] = spec
        _BY_DISPLAY[display_name] = name
        return func

    return deco


def all_filters() -> dict[str, FilterSpec]:
    return dict(_REGISTRY)


def get(name: str) -> FilterSpec:
    """The spec of our filter ``name`` (python name or display name)."""
    if name in _REGISTRY:
        return _REGISTRY[name]
    if name in _BY_DISPLAY:
        return _REGISTRY[_BY_DISPLAY[name]]
    hint = did_you_mean(name, list(_REGISTRY) + list(_BY_DISPLAY))
    raise UnknownFilterError(f"Unknown filter '{name}'.{hint} 'meshfilters list' shows the filters.")


def has(name: str) -> bool:
    return name in _REGISTRY or name in _BY_DISPLAY


__all__ = ["FilterSpec", "register", "get", "has", "all_filters", "unknown_parameter", "MeshfiltersError"]


def reference_markdown() -> str:
    """The README's filter reference, generated from the declarations of the
    filters this package ships (those defined under ``meshfilters.``; filters
    registered by other code, e.g. tests, are left out)."""
    out = []
    for name, spec in sorted(_REGISTRY.items()):
        if not spec.func.__module__.startswith("meshfilters."):
            continue
        out.append(f"### `{name}` — {spec.display_name}\n")
        out.append(spec.description.replace("|", "\\|") + "\n")
        out.append("| parameter | type | default | allowed | description |")
        out.append("|---|---|---|---|---|")
        for p in spec.params:
            d = repr(p.default) if not hasattr(p.default, "shape") else repr(p.to_text(p.default))
            cells = [f"`{p.name}`", p.kind, f"`{d}`", p.allowed(), p.description]
            out.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        out.append(f"\nReturns: {', '.join(f'`{k}`' for k in spec.returns) or '(nothing)'}\n")
    return "\n".join(out)


def readme_with_reference(text: str) -> str:
    """``text`` (the README) with the block between the reference markers regenerated."""
    start, end = "<!-- reference:start -->", "<!-- reference:end -->"
    a, b = text.index(start) + len(start), text.index(end)
    return text[:a] + "\n" + reference_markdown() + "\n" + text[b:]
