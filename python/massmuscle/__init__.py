"""massmuscle: the mass-enhanced Hill-type muscle in Python.

A muscle is a 1-D chain of N equal point masses joined by N - 1 Hill-type
contractile segments; mass 1 is fixed, mass N carries the load. SI units
everywhere; x grows from the fixed mass towards the free end; shortening is
a negative strain rate.

Functions: :func:`simulate`, :func:`sweep`, :func:`study`; the curves are in
:mod:`massmuscle.curves`. Bad input raises :class:`ValueError` (with the
message the ``massmuscle`` command gives); a simulation that cannot be
completed raises :class:`SimulationError`.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from typing import Any, Dict, Mapping, Optional, Union

import numpy as np

from . import _core
from . import curves
from ._core import SimulationError

__version__: str = _core.__version__
__all__ = ["simulate", "sweep", "study", "Result", "Table", "SimulationError", "curves", "__version__"]


@dataclass
class Result:
    """The result of :func:`simulate`.

    Arrays have one row per stored time (every accepted solver step plus the
    located events); per-mass arrays have one column per mass, mass 1 (fixed)
    first.

    Attributes:
        t: times, s, shape (T,).
        x, v, a: position (m), velocity (m/s) and acceleration (m/s^2) of
            every mass, shape (T, N).
        length: muscle length L = x_N - x_1, m, shape (T,).
        strain_rate: muscle strain rate v_N / L0, 1/s, shape (T,).
        kinetic_energy: J, shape (T,).
        segment_strain: strain of every segment, shape (T, N - 1).
        segment_force: tensile force of every segment, N, shape (T, N - 1).
        work: cumulative work on the masses by the contractile elements,
            the parallel elastic elements and the load, J, shape (T, 3).
        max_strain_rate: most negative muscle strain rate, 1/s.
        max_strain_rate_ratio: max_strain_rate / epsdot0 (1 when massless).
        t_peak: time of the peak, s.
        length_at_peak: L / L0 at the peak.
        prestretch: initial strain (simulation II), else None.
        status: "ok", "peak_not_interior", "no_shortening" or "unreachable".
        solver: solver statistics (steps, rejected_steps, rhs_evals,
            jacobian_evals, lu_decompositions, ...).
        summary: the full summary, as ``massmuscle simulate --json`` prints it.
    """

    max_strain_rate: float
    max_strain_rate_ratio: float
    t_peak: float
    length_at_peak: float
    prestretch: Optional[float]
    status: str
    solver: Dict[str, Any]
    summary: Dict[str, Any]
    t: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    x: np.ndarray = field(repr=False, default_factory=lambda: np.empty((0, 0)))
    v: np.ndarray = field(repr=False, default_factory=lambda: np.empty((0, 0)))
    a: np.ndarray = field(repr=False, default_factory=lambda: np.empty((0, 0)))
    length: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    strain_rate: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    kinetic_energy: np.ndarray = field(repr=False, default_factory=lambda: np.empty(0))
    segment_strain: np.ndarray = field(repr=False, default_factory=lambda: np.empty((0, 0)))
    segment_force: np.ndarray = field(repr=False, default_factory=lambda: np.empty((0, 0)))
    work: np.ndarray = field(repr=False, default_factory=lambda: np.empty((0, 3)))


def simulate(
    fibre: str = "fast",
    activation: float = 1.0,
    scale: Optional[float] = None,
    mass: Optional[float] = None,
    masses: int = 16,
    load: float = 0.01,
    protocol: str = "isotonic",
    prestretch: Union[str, float, None] = None,
    rtol: Optional[float] = None,
    atol: Optional[float] = None,
    t_end: Optional[float] = None,
    *,
    epsdot0: Optional[float] = None,
    curvature: Optional[float] = None,
    strain_limit: Optional[float] = None,
    time_limit: Optional[float] = None,
    max_steps: Optional[int] = None,
    record: bool = True,
) -> Result:
    """Run one simulation (the same keys as ``massmuscle simulate``).

    Args:
        fibre: "slow" (epsdot0 = -5 1/s, k = 0.18) or "fast" (-10 1/s, 0.29).
        activation: activation q in (0, 1].
        scale: linear scale factor of the 1.05 g rat plantaris (default 1);
            give ``scale`` or ``mass``, not both.
        mass: muscle mass in kg (solves for the scale factor).
        masses: number of point masses N >= 2 (the fixed one counts).
        load: external force as a fraction of F0 (>= 0).
        protocol: "isotonic" (simulation I) or "prestretch" (simulation II).
        prestretch: simulation II initial strain: "auto" (default) or a
            strain in (0, 0.5].
        rtol: relative tolerance (default 1e-8).
        atol: absolute tolerance, dimensionless: times L0 for positions and
            L0 |epsdot0| for velocities (default 1e-10).
        t_end: integrate to exactly this time, s; the peak is then the
            extremum over [0, t_end].
        epsdot0: custom maximum unloaded strain rate, 1/s (< 0).
        curvature: custom force-velocity curvature k (> 0).
        strain_limit: stop when a segment strain reaches this (default -0.5).
        time_limit: give up at this time, s (default 100 / |epsdot0|).
        max_steps: solver step limit.
        record: keep the time series (False: metrics only, faster).

    Returns:
        A :class:`Result`.

    Raises:
        ValueError: a parameter out of range (the message names it).
        SimulationError: the run failed (``.t`` in s, ``.segment``).
    """
    if scale is None and mass is None:
        scale = 1.0
    raw = _core.simulate(
        fibre=fibre, activation=activation, scale=scale, mass=mass, masses=masses, load=load,
        protocol=protocol, prestretch=prestretch, rtol=rtol, atol=atol, t_end=t_end,
        epsdot0=epsdot0, curvature=curvature, strain_limit=strain_limit,
        time_limit=time_limit, max_steps=max_steps, record=record,
    )
    summary = json.loads(raw.pop("summary"))
    return Result(
        max_strain_rate=summary["max_strain_rate"],
        max_strain_rate_ratio=summary["max_strain_rate_ratio"],
        t_peak=summary["t_peak"],
        length_at_peak=summary["length_at_peak"],
        prestretch=summary["prestretch"],
        status=summary["status"],
        solver=summary["solver"],
        summary=summary,
        **raw,
    )


class Table(dict):
    """A results table: column name -> numpy array (one entry per point, in
    the spec's order). Columns: the swept keys, ``mass_kg`` (kg),
    ``simulation`` ("I" or "II"), ``prestretch``, ``max_strain_rate`` (1/s),
    ``max_strain_rate_ratio``, ``t_peak`` (s), ``length_at_peak`` (L/L0),
    ``status``, ``message``. Missing values are NaN."""

    def to_pandas(self):  # -> pandas.DataFrame
        """The table as a pandas DataFrame (needs pandas installed)."""
        try:
            import pandas as pd
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError("Table.to_pandas() needs pandas: pip install pandas") from e
        return pd.DataFrame(dict(self))


def _table(raw: Mapping[str, Any]) -> Table:
    out = Table()
    for key, col in raw.items():
        if isinstance(col, np.ndarray):
            out[key] = col
            continue
        try:
            out[key] = np.array([float(v) for v in col])
        except ValueError:
            out[key] = np.array(col, dtype=object)
    return out


def sweep(
    spec: Union[str, os.PathLike, Mapping[str, Any]],
    out: Union[str, os.PathLike, None] = None,
    jobs: Optional[int] = None,
    force: bool = False,
) -> Table:
    """Run a parameter sweep in parallel on all cores (the GIL is released).

    Args:
        spec: a dict of simulate keys (kebab-case as in TOML, e.g.
            ``"t-end"``) to a value, a list of values, or a range
            ``{"start": 1, "stop": 25, "step": 1}``; or TOML text; or the
            path of a TOML file. The first key varies slowest.
        out: results folder (re-running into it resumes); a temporary folder
            if None.
        jobs: worker threads (default: one per core).
        force: discard results of a different spec found in ``out``.

    Returns:
        A :class:`Table`.
    """
    if isinstance(spec, os.PathLike) or (isinstance(spec, str) and os.path.isfile(spec)):
        with open(spec, encoding="utf-8") as f:
            spec = f.read()
    if isinstance(spec, Mapping):
        spec = {k.replace("_", "-"): v for k, v in spec.items()}
    if out is None:
        with tempfile.TemporaryDirectory(prefix="massmuscle-sweep-") as tmp:
            return _table(_core.sweep(spec, tmp, jobs=jobs, force=force))
    return _table(_core.sweep(spec, os.fspath(out), jobs=jobs, force=force))


def study(
    out: Union[str, os.PathLike] = "massmuscle-study",
    masses: int = 16,
    jobs: Optional[int] = None,
    force: bool = False,
) -> Table:
    """Reproduce the whole study (as ``massmuscle study``): 900 points, Figure
    S1, figures and report written to ``out``; returns the table."""
    return _table(_core.study(os.fspath(out), masses=masses, jobs=jobs, force=force))
