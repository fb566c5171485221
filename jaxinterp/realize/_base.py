"""Realizations: turning the blended metric (or edge lengths) of a frame into vertex positions.

A realization is an `equinox.Module` holding its options; called with an `Interpolator` and a
time `t` it returns the frame's shape `X` `(V, 2)` (placed rigidly afterwards by the
interpolator's alignment rule) and a dict of per-frame statistics. The strings accepted by
`Interpolator(realize=...)` name the realizations with default options: each class lists its
names (`names`), and `registry()` collects them from the subclasses.
"""

import functools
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
    #: The strings that name this realization in `Interpolator(realize=...)` and the CLI's
    #: `--realize` (with the options `from_name(name)` gives); empty for an unnamed one.
    names: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def from_name(cls, name: str) -> "AbstractRealization":
        """The realization called `name` (one of `names`) with its default options."""
        return cls()

    def __call__(self, interp, t: Float[Array, ""]) -> tuple[Float[Array, "V 2"], dict[str, Array]]:
        raise NotImplementedError

    def check(self, conn) -> None:
        """Raises `ValueError` if the mesh `conn` is one this realization does not support."""

    def supports_float32(self) -> bool:
        """Whether this realization, with its options, gives float32 frames within `1e-4` of the
        float64 frame (relative to the bounding-box diagonal; `tests/test_float32.py`). Where
        not, an interpolator built without `jax_enable_x64` refuses or warns."""
        return False


def _subclasses(cls: type[AbstractRealization]) -> list[type[AbstractRealization]]:
    out: list[type[AbstractRealization]] = []
    for sub in cls.__subclasses__():
        out.append(sub)
        out.extend(_subclasses(sub))
    return out


def registry() -> dict[str, Callable[[], AbstractRealization]]:
    """`name -> factory` of every realization class defined so far (its `names`).

    Built from the subclasses of `AbstractRealization`, so a realization defined anywhere (a
    plug-in) is known by its names as soon as its class exists; `jaxinterp.realize` imports the
    built-in ones.
    """
    out: dict[str, Callable[[], AbstractRealization]] = {}
    for cls in _subclasses(AbstractRealization):
        for name in cls.__dict__.get("names", ()):
            if name in out:
                raise ValueError(f"two realizations are named {name!r}")
            out[name] = functools.partial(cls.from_name, name)
    return out


def realization(realize: "str | AbstractRealization") -> AbstractRealization:
    """The realization named by `realize` (with default options), or `realize` itself."""
    if isinstance(realize, AbstractRealization):
        return realize
    names = registry()
    if realize not in names:
        raise ValueError(f"realize must be one of {tuple(names)} or a realization, got {realize!r}")
    return names[realize]()
