"""Realizations (Sec. 6): turning a frame's blended metric, or blended edge lengths, into a
planar mesh, and the global rigid motion that places it (Alg. 4 line 12).

Each realization is an `AbstractRealization` subclass; its `names` are the strings that select
it (`Interpolator(realize="lscm")`, the CLI's `--realize`), collected by `registry()` from the
subclasses, so a realization defined outside this package is a plug-in like the built-in ones.
"""

from ._align import (
    AbstractAlignment as AbstractAlignment,
    Anchors as Anchors,
    Centroid as Centroid,
)
from ._base import (
    AbstractRealization as AbstractRealization,
    realization as realization,
    registry as registry,
)
from ._baxter import Baxter as Baxter
from ._bff import BFF as BFF
from ._cetm import CETM as CETM
from ._local_global import LocalGlobal as LocalGlobal
from ._lscm import LSCM as LSCM
