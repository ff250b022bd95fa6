"""The segment's characteristic curves, vectorised over numpy arrays.

All are dimensionless (forces are in units of F0); strains are
(l - l0) / l0; strain rates are in 1/s, negative when shortening.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from . import _core

__all__ = ["Fa", "Fv", "Fp", "FIBRES"]

#: Fibre presets: name -> (epsdot0 in 1/s, curvature k).
FIBRES = {"slow": (-5.0, 0.18), "fast": (-10.0, 0.29)}


def _flat(x: ArrayLike, name: str) -> "tuple[np.ndarray, np.ndarray]":
    a = np.asarray(x)
    if a.dtype.kind not in "biuf":
        raise TypeError(f"argument '{name}' must be a number or an array of numbers, not {type(x).__name__}")
    a = a.astype(np.float64)
    return a, np.ascontiguousarray(a.ravel())


def Fa(strain: ArrayLike) -> np.ndarray:
    """Active force-strain curve (Otten): exp(-|((eps+1)^0.6 - 1)/0.3|^2.3).
    NaN where strain <= -1 (no segment length)."""
    a, flat = _flat(strain, "strain")
    return _core.active_force_length(flat).reshape(a.shape)


def Fv(strain_rate: ArrayLike, fibre: str = "fast", epsdot0: float | None = None,
       curvature: float | None = None) -> np.ndarray:
    """Force-strain-rate curve for a fibre preset, or custom epsdot0 (1/s, < 0)
    and curvature k (> 0), given together. Continuous at 0 with a kink;
    negative beyond epsdot0."""
    if (epsdot0 is None) != (curvature is None):
        given, missing = ("epsdot0", "curvature") if curvature is None else ("curvature", "epsdot0")
        raise ValueError(f"invalid value for `{missing}`: None (allowed: a number, given with {given}: "
                         "a custom fibre needs both; or neither, for the preset)")
    if fibre not in FIBRES:
        raise ValueError(f"invalid value for `fibre`: {fibre!r} (allowed: \"slow\" or \"fast\" (or give epsdot0 and curvature))")
    e0, k = FIBRES[fibre]
    a, flat = _flat(strain_rate, "strain_rate")
    return _core.force_velocity(flat, e0 if epsdot0 is None else epsdot0,
                                k if curvature is None else curvature).reshape(a.shape)


def Fp(strain: ArrayLike) -> np.ndarray:
    """Passive force-strain curve exp(-13.816 + 9.210 (eps + 1)); 0.0099917 at eps = 0."""
    a, flat = _flat(strain, "strain")
    return _core.passive_force_length(flat).reshape(a.shape)
