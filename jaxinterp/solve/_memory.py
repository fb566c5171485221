r"""A rough model of the memory an interpolation needs, and a check against the free memory.

`estimate_memory(n_vertices, n_faces, realize, n_frames)` predicts the growth of the process's
peak resident memory (RSS) caused by building an `Interpolator` and solving `n_frames` frames
with it on the CPU with the default solver (the host sparse Cholesky), *on top of* what the
process already holds (Python, JAX and jaxinterp imported, and the meshes). It is

    A + n * (B + E log2(n) + C * (batch - 1)) + n * D * (min(n_frames, cap) - 1),

with `n = max(F, 2 V)` and, per realization (bytes, fitted to `CALIBRATION`):

- `A`: the fixed cost (compiled code, XLA buffers);
- `B + E log2(n)`: the per-face cost of one frame (the mesh arrays, the soup, the sparse matrix
  and its factorizations). `E` is the factors' fill-in: under a fill-reducing ordering (AMD, or
  nested dissection) the factor of a planar mesh's matrix holds O(n log n) entries, so the cost
  per face grows with the size: for LSCM about 2.9 kB per face at 10k faces and 3.8 kB at 1M;
- `C`: the per-face cost of every further frame solved in the same batched (`vmap`) call,
  besides its factors (`D`);
- `D`: the per-face size of the sparse factors one more frame keeps. The host solver caches
  factorizations *across calls*, but each system (sparsity pattern) keeps at most
  `max(8, 2 batch)` of them (`jaxinterp._host_solve.RETAIN`) and refactors the oldest for a new
  frame, so `cap = min(cache_size // factorizations per frame, max(8, 2 batch))` frames' factors
  stay (factorizations per frame: 1 for LSCM and BFF, 2 for ARAP/AEAP, about 10 for CETM, whose
  Newton steps share one pattern and whose LSCM layout keeps one per frame; Baxter's matrix is
  the same for every frame, so `D = 0`): a 256-frame run of LSCM at 100k faces keeps 8 frames'
  factors, about 0.6 GB (`Cholesky(cache_size=1)` keeps one). A batched call keeps the factors
  of all its frames.

Each realization declares its model (`AbstractRealization.memory_model()`: the built-in ones
return those of `MODELS`, fitted here; a plug-in returns its own `MemoryModel`, or `None` to
skip the checks) and its solvers (`solvers()`, where the factor cache is read): this module
knows no realization.

The model is rough: it is fitted to measurements of one family of meshes (`CALIBRATION`, up to
1M faces; the table of measured against modelled peaks is in docs/performance.md, made by
`benchmarks/run_memory.py`), rounded up so that it under-estimates none of them by more than
10% and over-estimates none by more than 20% (`tests/test_memory.py`); it depends on the mesh's
shape only through its size, and with the `CG` solver (accelerators) there is no factor cache
(`D = 0`) while the working memory of CG differs (the memory of an accelerator is not
modelled). Use it to refuse a run that cannot fit (`check_memory`), not to plan one to the
megabyte.

The library checks it (`check_interpolation_memory`) when an `Interpolator` is built from
concrete inputs (one frame), when `T > 1` frames are solved in one call, and, in the command
line, for the whole run (all frames, `--batch` per call) before the interpolator is built. The
environment variable `JAXINTERP_MEMORY_LIMIT` overrides the memory taken as available: a size
(`"2G"`, `"512M"`, `"64K"`: powers of 1024, an optional `B` or `iB`; or plain bytes, `"1.5e9"`)
simulates a smaller (or larger) machine; `"off"` turns the check off. `Interpolator(...,
check_memory=False)` turns it off for one interpolator.
"""

import dataclasses
import math
import os
import re

__all__ = [
    "CALIBRATION",
    "ENV_LIMIT",
    "DEFAULT_CACHE_SIZE",
    "InsufficientMemoryError",
    "MODELS",
    "MemoryModel",
    "available_memory",
    "check_interpolation_memory",
    "check_memory",
    "estimate_memory",
    "memory_limit",
]

#: The environment variable that sets the memory taken as available, or turns the check off.
ENV_LIMIT = "JAXINTERP_MEMORY_LIMIT"

_KB = 1024
_MB = 1024**2


@dataclasses.dataclass(frozen=True)
class MemoryModel:
    """The memory model of a realization (see the module docstring for the formula).

    A realization declares its model (`AbstractRealization.memory_model()`); the built-in ones
    return those of `MODELS`, fitted to `CALIBRATION`. A plug-in may return one of these with its
    own coefficients, or any object with a `name` and an `estimate` method of the same signature.

    **Fields** (bytes): `name` (how messages name the job), `fixed` (`A`), `per_face` (`B`, one
    frame), `per_batched_frame` (`C`, per face and further frame of one call), `factors` (`D`,
    per face, one frame's cached factorizations), `factorizations_per_frame`, and `per_face_log`
    (`E`, per face and doubling of the size: the fill-in of the sparse factors).
    """

    name: str
    fixed: float
    per_face: float
    per_batched_frame: float
    factors: float
    factorizations_per_frame: int = 1
    per_face_log: float = 0.0

    def estimate(
        self, n_vertices: int, n_faces: int, n_frames: int, *, batch: int, cache_size: int | None
    ) -> int:
        """The bytes `n_frames` frames add to the peak, `batch` per call (`1 <= batch <=
        n_frames`), with a host factor cache of `cache_size` factorizations (`None`: the solver
        keeps none, as `CG`)."""
        n = max(n_faces, 2 * n_vertices)
        if cache_size is None:
            cached_frames, factors = 1, 0.0  # CG: no factorizations kept
        else:
            from ._host_solve import RETAIN  # a pattern keeps max(RETAIN, 2 batch) of them

            per_frame = self.factorizations_per_frame
            cap = max(1, min(cache_size // per_frame, max(RETAIN, 2 * batch)))
            cached_frames, factors = min(n_frames, cap), self.factors
        one = self.per_face + self.per_face_log * math.log2(n)
        total = self.fixed + n * (one + self.per_batched_frame * (batch - 1))
        total += n * factors * (cached_frames - 1)
        return int(total)


#: The models fitted to `CALIBRATION`, by the name of the built-in realization (and mode)
#: measured; each built-in realization's `memory_model()` is one. LSCM's `A`, `B`, `E`: relative
#: least squares over its single frames (10k to 1M faces); the others' `E` is LSCM's where they
#: solve its system (ARAP and AEAP start from it, CETM lays out with it), half of it where they
#: factor only a vertex Laplacian (Baxter, BFF), and their `A`, `B` fitted likewise; `D` from
#: frames one call after another (the earlier measurement where there is none); `C` the least
#: that leaves no batch more than 8% under. Every coefficient then rounded up by 3%. AEAP is
#: modelled as ARAP (one point measured, within the band).
MODELS: dict[str, MemoryModel] = {
    "lscm": MemoryModel("lscm", 215e6, 990, 150, 825, 1, per_face_log=140),
    "arap": MemoryModel("arap", 380e6, 950, 10, 1195, 2, per_face_log=140),
    "aeap": MemoryModel("aeap", 380e6, 950, 10, 1195, 2, per_face_log=140),
    "baxter": MemoryModel("baxter", 260e6, 840, 220, 0, 1, per_face_log=70),
    "bff": MemoryModel("bff", 255e6, 510, 60, 390, 1, per_face_log=70),
    "cetm": MemoryModel("cetm", 290e6, 2970, 920, 705, 10, per_face_log=140),
}

#: The factorizations `Cholesky()` keeps by default (its `cache_size`): the cache a model taken by
#: name assumes.
DEFAULT_CACHE_SIZE = 256

#: The measurements the model is fitted to: `(realize, n_vertices, n_faces, n_frames, batch,
#: growth of the peak RSS in bytes)`. `n_frames > batch` means frames solved one call after
#: another (`batch` frames per call) with the same interpolator. Measured with the QDLDL host
#: solver, each in a fresh process (growth of `VmHWM` from after the imports and the mesh to
#: after the frames; frames at t evenly spaced in [0.3, 0.7], t = 0.5 for one frame).
CALIBRATION: tuple[tuple[str, int, int, int, int, int], ...] = (
    ("lscm", 5245, 10064, 1, 1, 231892 * _KB),
    ("lscm", 5245, 10064, 8, 8, 322868 * _KB),
    ("lscm", 15355, 29973, 1, 1, 287668 * _KB),
    ("lscm", 15355, 29973, 8, 8, 495260 * _KB),
    ("lscm", 51063, 100782, 1, 1, 524164 * _KB),
    ("lscm", 51063, 100782, 8, 1, 1084448 * _KB),
    ("lscm", 51063, 100782, 8, 8, 1142816 * _KB),
    ("lscm", 152922, 303518, 1, 1, 1231196 * _KB),
    ("lscm", 152922, 303518, 8, 1, 2872104 * _KB),
    ("lscm", 152922, 303518, 8, 8, 3078576 * _KB),
    ("lscm", 506678, 1009112, 1, 1, 3813576 * _KB),
    ("arap", 5245, 10064, 1, 1, 391044 * _KB),
    ("arap", 5245, 10064, 8, 8, 475804 * _KB),
    ("arap", 51063, 100782, 1, 1, 656364 * _KB),
    ("arap", 51063, 100782, 8, 1, 1482048 * _KB),
    ("arap", 51063, 100782, 8, 8, 1613204 * _KB),
    ("arap", 152922, 303518, 1, 1, 1396908 * _KB),
    ("aeap", 51063, 100782, 1, 1, 644488 * _KB),
    ("baxter", 5245, 10064, 1, 1, 259628 * _KB),
    ("baxter", 5245, 10064, 8, 8, 302356 * _KB),
    ("baxter", 51063, 100782, 1, 1, 454312 * _KB),
    ("baxter", 51063, 100782, 8, 8, 528124 * _KB),
    ("baxter", 152922, 303518, 1, 1, 841056 * _KB),
    ("bff", 5245, 10064, 1, 1, 254108 * _KB),
    ("bff", 5245, 10064, 8, 8, 311600 * _KB),
    ("bff", 51063, 100782, 1, 1, 409956 * _KB),
    ("bff", 51063, 100782, 8, 8, 698304 * _KB),
    ("bff", 152922, 303518, 1, 1, 748840 * _KB),
    ("cetm", 5245, 10064, 1, 1, 322976 * _KB),
    ("cetm", 5245, 10064, 8, 8, 470740 * _KB),
    ("cetm", 51063, 100782, 1, 1, 767372 * _KB),
    ("cetm", 51063, 100782, 8, 8, 1797864 * _KB),
    ("cetm", 152922, 303518, 1, 1, 1904536 * _KB),
)


class InsufficientMemoryError(ValueError, MemoryError):
    """An interpolation would need more memory than is available (both a `ValueError` and a
    `MemoryError`). Attributes `needed` and `available`, in bytes."""

    def __init__(self, message: str, *, needed: int, available: int):
        super().__init__(message)
        self.needed = needed
        self.available = available


def _model_and_cache(realize) -> tuple[MemoryModel, int | None]:
    """The memory model of `realize` and its factor cache size (`None` when its solvers cache no
    factorizations): `realize` is a realization (its `memory_model()` and `solvers()`), a
    `MemoryModel` (the default solver's cache), or the name of one of `MODELS`."""
    from ._linear_solve import Cholesky

    if isinstance(realize, str):
        if realize not in MODELS:
            raise ValueError(
                f"realize must be one of {tuple(MODELS)} (the calibrated models, by name), a"
                f" realization object or a MemoryModel, got {realize!r}"
            )
        return MODELS[realize], DEFAULT_CACHE_SIZE
    if isinstance(realize, MemoryModel):
        return realize, DEFAULT_CACHE_SIZE
    declare = getattr(type(realize), "memory_model", None)
    model = None if declare is None else realize.memory_model()
    if model is None:
        raise ValueError(f"no memory model for the realization {type(realize).__name__}")
    caches = [s.cache_size for s in realize.solvers() if isinstance(s, Cholesky)]
    return model, (max(caches) if caches else None)


def estimate_memory(
    n_vertices: int,
    n_faces: int,
    realize="lscm",
    n_frames: int = 1,
    *,
    batch: int | None = None,
) -> int:
    """A rough estimate, in bytes, of the memory an interpolation adds to the process's peak.

    See the module docstring for the model and its calibration.

    **Arguments:**

    - `n_vertices`, `n_faces`: the mesh's size.
    - `realize`: a realization object, whose `memory_model()` is used (and its
      `Cholesky(cache_size=...)` taken into account; a `CG` solver keeps no factors); or a
      `MemoryModel`, or the name of one of `MODELS` (`"lscm"`, `"arap"`, `"aeap"`, `"baxter"`,
      `"bff"`, `"cetm"`: the built-in realizations with the default host solver). For a plug-in
      known by name, pass `jaxinterp.realize.realization(name)`.
    - `n_frames`: how many frames the interpolator solves in all (their factorizations stay
      cached).
    - `batch`: frames per call (one `vmap`-ed computation); default `n_frames` (all at once).

    **Returns:** the estimate in bytes (an `int`).

    **Raises:** `ValueError` for sizes out of range, an unknown model name, or a realization
    without a memory model.
    """
    n_vertices, n_faces, n_frames = int(n_vertices), int(n_faces), int(n_frames)
    if n_vertices < 3 or n_faces < 1:
        raise ValueError(f"a mesh has at least 3 vertices and 1 face, got {n_vertices}, {n_faces}")
    if n_frames < 1:
        raise ValueError(f"n_frames must be at least 1, got {n_frames}")
    batch = n_frames if batch is None else min(int(batch), n_frames)
    if batch < 1:
        raise ValueError(f"batch must be at least 1, got {batch}")
    model, cache = _model_and_cache(realize)
    return int(model.estimate(n_vertices, n_faces, n_frames, batch=batch, cache_size=cache))


def available_memory() -> int:
    """The physical memory available now, in bytes.

    `MemAvailable` of `/proc/meminfo` (Linux: the free memory plus the page cache and other
    memory the kernel can reclaim without swapping); where that is missing, the free pages
    `SC_AVPHYS_PAGES * SC_PAGE_SIZE` (which leave the reclaimable cache out, so can be much less
    after heavy file I/O). Neither knows of a container's cgroup limit: set
    `JAXINTERP_MEMORY_LIMIT` there.
    """
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    value, unit = line.split()[1:3]
                    return int(value) * {"kB": 1024}.get(unit, 1)
    except (OSError, ValueError, IndexError):
        pass
    return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))


_SIZE = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([kKmMgGtT]?)(i?[bB])?\s*$")


def memory_limit() -> int | None:
    """The memory `JAXINTERP_MEMORY_LIMIT` sets as available, in bytes; `None` when it is unset
    or empty (ask the operating system: `available_memory()`), `-1` when it is `"off"` (no
    check).

    **Raises:** `ValueError` naming the variable when its value is not a size (`"2G"`, `"512M"`,
    `"64KiB"`, `"1.5e9"`; powers of 1024) or `"off"`.
    """
    text = os.environ.get(ENV_LIMIT, "").strip()
    if not text:
        return None
    if text.lower() in ("off", "none", "false", "no"):
        return -1
    m = _SIZE.match(text)
    if m is None:
        raise ValueError(
            f"{ENV_LIMIT}={text!r} is not a memory size: use bytes ('1500000000', '1.5e9'), a"
            " size with a suffix K, M, G or T (powers of 1024: '512M', '2G', '2GiB'), or 'off'"
        )
    factor = 1024 ** " kmgt".index((m.group(2) or " ").lower())
    return int(float(m.group(1)) * factor)


def _gb(x: float) -> str:
    return f"{x / 1e9:.3g} GB"


_ADVICE = (
    "solve fewer frames per call (a smaller batch), cache fewer factorizations"
    " (solver=jaxinterp.Cholesky(cache_size=1)), or use a coarser mesh"
)
_SKIP = f"pass check_memory=False to jaxinterp.Interpolator or set {ENV_LIMIT}=off"


def check_memory(
    estimate: int,
    available: int | None = None,
    *,
    what: str = "",
    source: str = "",
    advice: str | None = None,
) -> None:
    """Raise `InsufficientMemoryError` (a `ValueError` and a `MemoryError`) when `estimate`
    bytes (from `estimate_memory`) exceed the `available` memory (default `available_memory()`).

    **Arguments:**

    - `estimate`: the bytes needed.
    - `available`: the bytes available; `None` asks the operating system.
    - `what`: how the message names the job, e.g. `"LSCM of 100000 faces, 16 frames"`.
    - `source`: where `available` comes from, for the message (e.g. `"JAXINTERP_MEMORY_LIMIT=1G"`).
    - `advice`: what the message suggests, and how to skip the check, in terms the caller can
      act on (the command line has no `Cholesky` options); default: the library's options.
    """
    estimate = int(estimate)
    available = available_memory() if available is None else int(available)
    if estimate > available:
        job = f"the interpolation ({what})" if what else "the interpolation"
        where = f" ({source})" if source else ""
        raise InsufficientMemoryError(
            f"{job} needs about {_gb(estimate)} of memory, more than the {_gb(available)}"
            f" available{where}: {advice or _ADVICE} (estimate from"
            " jaxinterp.solve.estimate_memory, a rough model; to skip the check,"
            f" {_SKIP if advice is None else f'set {ENV_LIMIT}=off'})",
            needed=estimate,
            available=available,
        )


def check_interpolation_memory(
    n_vertices: int,
    n_faces: int,
    realize="lscm",
    n_frames: int = 1,
    *,
    batch: int | None = None,
    available: int | None = None,
    extra: int = 0,
    advice: str | None = None,
) -> int | None:
    """`check_memory(estimate_memory(...))` with the limit of `JAXINTERP_MEMORY_LIMIT`.

    The memory taken as available is `available` if given, else the value of
    `JAXINTERP_MEMORY_LIMIT`, else `available_memory()`. Nothing is checked when the variable is
    `"off"` or when `realize` has no memory model (its `memory_model()` is `None`);
    sizes `estimate_memory` refuses (fewer than 3 vertices, no face) are left to the mesh checks.

    `extra`: bytes the caller holds besides (e.g. the command line's per-frame records), added to
    the estimate; `advice`: as in `check_memory`.

    **Returns:** the estimate in bytes, or `None` when nothing was checked.

    **Raises:** `InsufficientMemoryError` (a `ValueError`) when the estimate exceeds the
    available memory; `ValueError` for a malformed `JAXINTERP_MEMORY_LIMIT`.
    """
    source = ""
    if available is None:
        limit = memory_limit()
        if limit == -1:
            return None
        if limit is not None:
            available, source = limit, f"{ENV_LIMIT}={os.environ[ENV_LIMIT].strip()}"
    try:
        name = _model_and_cache(realize)[0].name
        estimate = estimate_memory(n_vertices, n_faces, realize, n_frames, batch=batch)
    except ValueError:
        return None
    estimate += int(extra)
    frames = f"{n_frames} frame{'s' if n_frames != 1 else ''}"
    if batch is not None and batch < n_frames:
        frames += f", {batch} per call"
    what = f"{name} of {n_faces} faces and {n_vertices} vertices, {frames}"
    check_memory(estimate, available, what=what, source=source, advice=advice)
    return estimate
