"""Type stubs of the compiled core (use the functions of `massmuscle`)."""

from typing import Any, Dict, Optional, Union
import numpy as np

__version__: str

class SimulationError(RuntimeError):
    """A simulation that could not be completed."""

    t: float
    segment: Optional[int]

def simulate(
    fibre: Optional[str] = ...,
    activation: Optional[float] = ...,
    scale: Optional[float] = ...,
    mass: Optional[float] = ...,
    masses: Optional[int] = ...,
    load: Optional[float] = ...,
    protocol: Optional[str] = ...,
    prestretch: Union[str, float, None] = ...,
    rtol: Optional[float] = ...,
    atol: Optional[float] = ...,
    t_end: Optional[float] = ...,
    epsdot0: Optional[float] = ...,
    curvature: Optional[float] = ...,
    strain_limit: Optional[float] = ...,
    time_limit: Optional[float] = ...,
    max_steps: Optional[int] = ...,
    record: bool = ...,
) -> Dict[str, Any]: ...
def sweep(spec: Union[str, Dict[str, Any]], out: str, jobs: Optional[int] = ..., force: bool = ...) -> Dict[str, Any]: ...
def study(out: str, masses: int = ..., jobs: Optional[int] = ..., force: bool = ...) -> Dict[str, Any]: ...
def active_force_length(strain: np.ndarray) -> np.ndarray: ...
def force_velocity(strain_rate: np.ndarray, epsdot0: float, curvature: float) -> np.ndarray: ...
def passive_force_length(strain: np.ndarray) -> np.ndarray: ...
