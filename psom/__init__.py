"""psom: the Parameterized Self-Organizing Map.

A continuous associative memory built instantly from a handful of
topologically ordered samples (Ritter 1993; Walter & Ritter 1996).

>>> import numpy as np, psom
>>> axes = [psom.chebyshev_nodes(4, 0, 1), psom.chebyshev_nodes(4, 0, 1)]
>>> net = psom.PSOM.from_function(axes, lambda s: np.c_[s, s[:, 0] * s[:, 1]])
>>> net.complete([0.5, np.nan, 0.2], p=[1, 0, 1]).x.round(3)   # x2 from x1 and x3
array([0.5, 0.4, 0.2])
"""

from ._basis import barycentric_weights, lagrange_basis, tensor_basis
from ._io import load, save
from ._nodes import chebyshev_nodes, equidistant_nodes, grid_points
from ._psom import PSOM, LocalPSOM
from ._search import CompletionResult, Schedule
from ._som import SOM

__all__ = [
    "PSOM", "LocalPSOM", "SOM", "Schedule", "CompletionResult",
    "chebyshev_nodes", "equidistant_nodes", "grid_points",
    "lagrange_basis", "tensor_basis", "barycentric_weights",
    "save", "load",
]
__version__ = "0.1.0"
