"""Exceptions raised by tapdem.

Every failure reported by the Fortran core arrives as a :class:`TapdemError` subclass carrying the
core's message; invalid input (a scene field, a namelist line, an array of the wrong shape) is an
:class:`InputError`, which is also a :class:`ValueError`.
"""

__all__ = [
    "TapdemError",
    "InputError",
    "NamelistError",
    "StateError",
    "NumericalError",
    "TapdemIOError",
    "TapdemMemoryError",
]


class TapdemError(RuntimeError):
    """Base class of every error tapdem raises."""


class InputError(TapdemError, ValueError):
    """A parameter, namelist value or input array is not allowed; the message names it."""


class NamelistError(InputError):
    """A namelist record could not be read; the message names the line."""


class StateError(TapdemError):
    """A call out of order, e.g. stepping a simulation that was never set up."""


class NumericalError(TapdemError, FloatingPointError):
    """A numerical blow-up: NaN, runaway overlap or a particle lost."""


class TapdemIOError(TapdemError, OSError):
    """A file could not be opened or read by the core."""


class TapdemMemoryError(TapdemError, MemoryError):
    """The core could not allocate memory."""
