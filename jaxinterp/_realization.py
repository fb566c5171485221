"""Realizations: turning the blended metric (or edge lengths) of a frame into vertex positions.

A realization is an `equinox.Module` holding its options; called with an `Interpolator` and a
time `t` it returns the frame's shape `X` `(V, 2)` (placed rigidly afterwards by the
interpolator's alignment rule) and a dict of per-frame statistics. The strings accepted by
`Interpolator(realize=...)` name the realizations with default options.
"""

from collections.abc import Callable
from typing import ClassVar

import equinox as eqx
from jaxtyping import Array, Float


class AbstractRealization(eqx.Module):
    """Base class of realizations; see the module docstring.

    `blends_edge_lengths` (a class attribute) is True for the realizations that take the
    edge-length blending of Alg. 3 (BFF, CETM), False for those that take the per-face blending
    of Alg. 1/2: it tells the interpolator which quantities must stay positive when linear or
    square-root blending extrapolates.
    """

    blends_edge_lengths: ClassVar[bool] = False

    def __call__(self, interp, t: Float[Array, ""]) -> tuple[Float[Array, "V 2"], dict[str, Array]]:
        raise NotImplementedError

    def check(self, conn) -> None:
        """Raises `ValueError` if the mesh `conn` is one this realization does not support."""

    def supports_float32(self) -> bool:
        """Whether this realization, with its options, gives float32 frames within `1e-4` of the
        float64 frame (relative to the bounding-box diagonal; `tests/test_float32.py`). Where
        not, an interpolator built without `jax_enable_x64` refuses or warns."""
        return False


def _registry() -> dict[str, Callable[[], AbstractRealization]]:
    from ._baxter import Baxter
    from ._bff import BFF
    from ._cetm import CETM
    from ._local_global import aeap, arap
    from ._lscm import LSCM

    return {"lscm": LSCM, "arap": arap, "aeap": aeap, "baxter": Baxter, "bff": BFF, "cetm": CETM}


def realization(realize: "str | AbstractRealization") -> AbstractRealization:
    """The realization named by `realize` (with default options), or `realize` itself."""
    if isinstance(realize, AbstractRealization):
        return realize
    registry = _registry()
    if realize not in registry:
        raise ValueError(
            f"realize must be one of {tuple(registry)} or a realization, got {realize!r}"
        )
    return registry[realize]()
