"""Deformations that make interpolation targets: Tutte's embedding and Cauchy-coordinate cages.

These are NumPy/SciPy input generators (the paper's Sec. 7 targets), not part of the
differentiable path.
"""

from ._arap import arap as arap
from ._cauchy import (
    cage_around as cage_around,
    cauchy as cauchy,
    cauchy_coordinates as cauchy_coordinates,
)
from ._tutte import tutte as tutte
