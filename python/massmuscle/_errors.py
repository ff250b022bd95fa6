"""The package's exceptions and warnings (defined in Python so that they
live in the ``massmuscle`` namespace and survive pickling, e.g. between the
processes of a pool)."""

from __future__ import annotations

from typing import Optional, Tuple, Type

__all__ = ["SimulationError", "MassmuscleWarning", "UnknownKeyError"]


class SimulationError(RuntimeError):
    """A simulation that could not be completed.

    Attributes:
        message: what happened (``str(e)``), with the time once.
        t: the time the run reached, s (None if unknown).
        segment: the segment involved, **0-based** like the columns of
            ``Result.segment_strain`` (segment k joins masses k and k + 1,
            mass 0 being the fixed one); None if no segment is involved.
            The message counts segments from 1, as the CLI does.
        partial: the solution up to the failure, a dict of numpy arrays with
            the names of :class:`Result` (``t``, ``x``, ``v``, ``a``,
            ``segment_strain``, ...), when the run recorded one
            (``simulate(record=True)``, the default); else None. It does not
            survive pickling.
    """

    def __init__(self, message: str, t: Optional[float] = None, segment: Optional[int] = None):
        super().__init__(message)
        self.message = message
        self.t = t
        self.segment = segment
        self.partial = None

    def __reduce__(self) -> Tuple[Type["SimulationError"], Tuple[str, Optional[float], Optional[int]]]:
        return (type(self), (self.message, self.t, self.segment))

    def __str__(self) -> str:
        return self.message


class UnknownKeyError(TypeError, ValueError):
    """A key that is not a simulation key, in :func:`massmuscle.simulate`'s
    keywords or in a sweep spec (the message suggests the nearest keys).
    Both a :class:`TypeError` (as Python raises for an unexpected keyword)
    and a :class:`ValueError` (as for a bad value in a spec), so the same
    mistake is caught by the same ``except`` everywhere."""


class MassmuscleWarning(UserWarning):
    """A run that finished with a status other than ``"ok"`` (its metrics
    need care: e.g. ``peak_not_interior``); ``strict=True`` raises
    :class:`SimulationError` instead."""


SimulationError.__module__ = "massmuscle"
MassmuscleWarning.__module__ = "massmuscle"
UnknownKeyError.__module__ = "massmuscle"
