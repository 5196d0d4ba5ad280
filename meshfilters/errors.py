"""Exception types.  Every message is one line that names the file, filter or
parameter at fault and what was expected; the CLI prints it without a traceback."""
from __future__ import annotations

import difflib
from typing import Iterable, Mapping


class MeshfiltersError(ValueError):
    """Base class of every error this package raises on bad input."""


class ParameterError(MeshfiltersError):
    """A filter parameter has the wrong name, type or value."""


class UnknownFilterError(MeshfiltersError):
    """No filter of that name (ours or MeshLab's)."""


class ScriptError(MeshfiltersError):
    """A filter script (.mlx or Python chain) is malformed or names an unknown filter."""


class InputError(MeshfiltersError):
    """An input file or MeshSet cannot be used (missing, unreadable, empty, wrong data)."""


class FitError(MeshfiltersError):
    """A fit is ill-posed: singular system, too few points, empty domain."""


# difflib's own default: a suggestion below it is more often noise than the name meant
HINT_CUTOFF = 0.6


def did_you_mean(name: str, pool: Iterable[str], n: int = 3, cutoff: float = HINT_CUTOFF,
                 *, show: Mapping[str, str] | None = None) -> str:
    """The hint ``" Did you mean 'a', 'b'?"`` for the names of ``pool`` closest to ``name``
    (``difflib`` ratio at least ``cutoff``, at most ``n``, best first), or ``""``.

    With ``show``, a match is shown as ``show[match]`` (several forms in ``pool`` may
    show the same name).  ``name`` itself is never suggested.
    """
    forms = list(pool)
    close: list[str] = []
    for form in difflib.get_close_matches(name, forms, n=max(1, len(forms)), cutoff=cutoff):
        shown = form if show is None else show[form]
        if shown not in close and shown != name:
            close.append(shown)
    return f" Did you mean {', '.join(repr(c) for c in close[:n])}?" if close else ""
