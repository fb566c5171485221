"""Realizations: turning the blended metric (or edge lengths) of a frame into vertex positions.

A realization is an `equinox.Module` holding its options; called with an `Interpolator` and a
time `t` it returns the frame's shape `X` `(V, 2)` (placed rigidly afterwards by the
interpolator's alignment rule) and a dict of per-frame statistics. The strings accepted by
`Interpolator(realize=...)` name the realizations with default options: each class lists its
names (`names`), and `registry()` collects them from the subclasses.
"""

import dataclasses
from typing import ClassVar

import equinox as eqx
from jaxtyping import Array, Float

from ..solve._linear_solve import LinearSolver
from ..solve._memory import MemoryModel

#: Why `jaxinterp.CG` cannot serve float32 (`AbstractRealization.float32_limit`).
CG_FLOAT32_LIMIT = (
    "with jaxinterp.CG as a solver, the conjugate gradients run in float32, where no tolerance"
    " is both reachable and accurate enough: the float64 defaults (rtol 1e-10, 1e-12) are never"
    " reached (the relative residual stalls at 5e-6 to 1e-5 on a 300-face mesh, and higher on"
    " larger ones), and at rtol=1e-5 an LSCM gradient was already 6e-4 off the float64 one (the"
    " bar is 1e-3); pass solver=jaxinterp.Cholesky() (factored and solved in float64 on the host"
    " whatever the dtype, also from an accelerator)"
)


class AbstractRealization(eqx.Module):
    """Base class of realizations; see the module docstring.

    A subclass is a plug-in: it declares

    - `names` (a class attribute): the strings that select it in `Interpolator(realize=...)`,
      `PoseBlend`, `Keyframes` and the CLI's `--realize`, with the options `from_name(name)`
      gives (default: the class's defaults); empty for a realization used only as an object;
    - `memory_model()`: the model of the memory it needs (`jaxinterp.solve.MemoryModel`), which
      `jaxinterp.solve.estimate_memory` and the memory checks of `Interpolator`, `PoseBlend` and
      the command line use; `None` (the default) skips the check;
    - `solvers()`: the linear solvers it uses (by default its fields holding one), from which
      the memory model reads the host factor cache and the interpolator the float32 and
      sharding rules of the host solver;
    - its capabilities (class attributes): `blends_edge_lengths` and `realizes_soup`.

    **Capabilities:**

    - `blends_edge_lengths`: True for the realizations that take the edge-length blending of
      Alg. 3 (BFF, CETM), False for those that take the per-face blending of Alg. 1/2: it tells
      the interpolator which quantities must stay positive when linear or square-root blending
      extrapolates. Such a realization reads its lengths through
      `jaxinterp.blend._lengths.blended_lengths(interp, t, pairs)`, which the frames of
      `jaxinterp.PoseBlend` answer with the poses' blended lengths.
    - `realizes_soup`: True for a realization that reads of the interpolator only `conn`, `V0`
      and the blended soup `soup(t)` (LSCM, Local/Global): it realizes any triangle soup, such
      as the pose blend's (`jaxinterp.PoseBlend`, `Keyframes(spline="bspline")`).
    - `pads`: True for a realization whose frame is unchanged (to rounding) on a padded mesh
      (`jaxinterp.realize._padded`), so that meshes of one size bucket share its compiled
      program (`jaxinterp.Programs(padding=...)`); False keeps every mesh at its own size.
    - `batch_checks`: False for a realization whose batch of frames `checkify` cannot
      functionalize (a `while_loop` under `vmap`, e.g. CETM's Newton iteration), so that
      `jaxinterp.Programs` runs its batches with `equinox.error_if` without trying first.
    """

    blends_edge_lengths: ClassVar[bool] = False
    realizes_soup: ClassVar[bool] = False
    pads: ClassVar[bool] = False
    batch_checks: ClassVar[bool] = True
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

    def memory_model(self) -> MemoryModel | None:
        """The model of the memory a run of this realization needs (with its options): an object
        with a `name` (for messages) and `estimate(n_vertices, n_faces, n_frames, batch=...,
        cache_size=...)` in bytes, such as a `jaxinterp.solve.MemoryModel` (the built-in
        realizations return the models fitted to their measurements, `solve._memory.MODELS`).
        `None`: no model, the memory checks skip this realization."""
        return None

    def solvers(self) -> tuple[LinearSolver, ...]:
        """The linear solvers this realization uses (`jaxinterp.CG`, `jaxinterp.Cholesky`): by
        default those of its fields that hold one, in field order. The memory model reads the
        host solver's factor cache from them; the interpolator, whether the host solver runs
        (float32, sharding over CPU devices)."""
        fields = (getattr(self, f.name) for f in dataclasses.fields(self))
        return tuple(v for v in fields if isinstance(v, LinearSolver))

    def supports_float32(self) -> bool:
        """Whether this realization, with its options, gives float32 frames within `1e-4` of the
        float64 frame (relative to the bounding-box diagonal) and gradients within `1e-3`
        (`tests/test_float32.py`). Where not, an interpolator built without `jax_enable_x64`
        raises `ValueError` with `float32_limit()` as the reason."""
        return False

    def float32_limit(self) -> str:
        """Why this realization, with its options, cannot serve float32 (read for the refusal's
        message when `supports_float32()` is False): by default the conjugate-gradient reason
        when one of its solvers is `jaxinterp.CG`, else that it does not declare support."""
        if any(not s.on_host for s in self.solvers()):
            return CG_FLOAT32_LIMIT
        return "it does not declare float32 support (AbstractRealization.supports_float32)"


def _subclasses(cls: type[AbstractRealization]) -> list[type[AbstractRealization]]:
    out: list[type[AbstractRealization]] = []
    for sub in cls.__subclasses__():
        out.append(sub)
        out.extend(_subclasses(sub))
    return out


def registry() -> dict[str, type[AbstractRealization]]:
    """`name -> class` of every realization class defined so far (its `names`), sorted by name;
    `registry()[name].from_name(name)` is the realization with its default options.

    Built from the live subclasses of `AbstractRealization`, so a realization defined anywhere (a
    plug-in) is known by its names as soon as its class exists, and no longer once it is gone;
    `jaxinterp.realize` imports the built-in ones. A class defined again under the same module
    and qualified name (a module reloaded, a notebook cell run again) replaces the earlier one.

    **Raises:** `ValueError` when two different classes claim the same name.
    """
    out: dict[str, type[AbstractRealization]] = {}
    for cls in _subclasses(AbstractRealization):
        for name in cls.__dict__.get("names", ()):
            other = out.get(name)
            if other is not None and _qualified(other) != _qualified(cls):
                raise ValueError(
                    f"two realizations are named {name!r}: {_qualified(other)} and"
                    f" {_qualified(cls)}; give one of them other names"
                )
            out[name] = cls  # the later definition of one class replaces the earlier
    return dict(sorted(out.items()))


def _qualified(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def realization(realize: "str | AbstractRealization") -> AbstractRealization:
    """The realization named by `realize` (with default options), or `realize` itself.

    **Raises:** `ValueError` listing the names of `registry()` when `realize` is neither a
    realization nor one of them.
    """
    if isinstance(realize, AbstractRealization):
        return realize
    classes = registry()
    if not isinstance(realize, str) or realize not in classes:
        raise ValueError(
            f"realize must be one of {tuple(classes)} or a realization (a"
            f" jaxinterp.AbstractRealization), got {realize!r}"
        )
    return classes[realize].from_name(realize)
