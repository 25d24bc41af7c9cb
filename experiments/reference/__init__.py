"""The independent NumPy float64 reference of the closed loop (it imports nothing of flexjax):
the plant and its hybrid step, the trajectory and GL operators, the loop and its metrics,
the free arm's excitation run."""

from .excitation import excite_reference
from .loop import SERIES, SURFACES, metrics_reference, simulate_reference

__all__ = [
    "SERIES",
    "SURFACES",
    "excite_reference",
    "metrics_reference",
    "simulate_reference",
]
