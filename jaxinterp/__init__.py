"""jaxinterp: planar shape interpolation with logarithmic metric blending.

An implementation of Feldman & Ben-Chen, "On Planar Shape Interpolation With Logarithmic Metric
Blending" (SIGGRAPH 2025) in JAX: jit-compiled, vmapped over frames and differentiable with respect
to `t` and the vertices. Use float64 (`jax.config.update("jax_enable_x64", True)`).

The public names are listed in `__init__.pyi`, by stage of the pipeline, the one list (explicit
re-exports, as in any package) that type checkers read; each is imported on first use
(`jaxinterp._lazy`), so that `import jaxinterp` and the command line's `--help` and argument
errors do not import JAX. The stages are subpackages with public names of their own:
`geometry -> blend -> realize -> frame` (`Interpolator`), `solve` beneath them, `poses` above,
`inputs`, `deform` and `plot` around; `docs/architecture.md` describes them.
"""

from ._lazy import attach

__version__ = "0.1.0"

__getattr__, __dir__, __all__ = attach(__name__, __file__)
