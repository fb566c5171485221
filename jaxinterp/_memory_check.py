"""When an interpolator checks that its work fits in memory, before anything large is allocated.

The model (the peak memory of building an interpolator and solving `n_frames` frames, and the
memory taken as available: `JAXINTERP_MEMORY_LIMIT`, else `MemAvailable` of `/proc/meminfo`)
is `jaxinterp.solve._memory`; this is the policy around it:

- when the interpolator is built from concrete inputs, for one frame, from the shapes alone
  (before the mesh's validation allocates anything of its size);
- when a batch of `T > 1` times is solved in one call, for its `T` frames (a batch's frames are
  one `vmap`-ed computation, whose memory grows with `T`);
- never under a transformation (the shapes are those of one traced computation) and never when
  the interpolator was built with `check_memory=False`.

A refusal is `jaxinterp.solve._memory.InsufficientMemoryError` (a `ValueError` and a
`MemoryError`) giving the estimate and the memory available.
"""

from typing import Any

import numpy as np

from .realize import AbstractRealization
from .solve import _memory


def check_build(V0: Any, F: Any, realization: AbstractRealization, traced: bool) -> None:
    """The check of one frame when an interpolator is built (`V0` `(V, 2)`, `F` `(F, 3)`)."""
    if not traced and np.ndim(V0) == np.ndim(F) == 2:
        _memory.check_interpolation_memory(np.shape(V0)[0], np.shape(F)[0], realization, n_frames=1)


def check_batch(interp: Any, t: Any) -> None:
    """The check of the `T` frames of a 1-D `t` with `T > 1`, solved in one call."""
    if interp.check_memory and np.ndim(t) == 1 and np.shape(t)[0] > 1:
        _memory.check_interpolation_memory(
            interp.conn.n_vertices, interp.conn.n_faces, interp.realization, n_frames=t.shape[0]
        )
