"""Exception types.  Every message is one line that names the file, filter or
parameter at fault and what was expected; the CLI prints it without a traceback."""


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
