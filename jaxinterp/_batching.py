"""An eager batch of frames on the CPU, run as chunks of its frames in parallel threads.

XLA's CPU runtime runs concurrent executions in parallel, and a single frame keeps about one
core busy (its sparse factorization, or the iterations of Local/Global), which a `vmap`-ed batch
of large frames does not improve on: its scatters cost as much per frame, and an iterative
realization runs every frame of the batch to the slowest one's iteration count. So the frames
are cut into chunks of at most about `CHUNK_FACES` faces in all (large meshes: a few frames a
chunk; small ones: a chunk per thread, where `vmap` saves dispatch). Each chunk is the same
compiled computation as the whole batch (the last chunk padded with copies of the last time),
so the frames are those of one `vmap`-ed call. A chunk of one frame of an interpolator runs
the single frame's program instead (a `vmap`-ed call gives the single calls' frames, up to the
rounding of other kernels): a batch of one or two frames of a small mesh, or any batch of a
mesh of more than `CHUNK_FACES // 2` faces, compiles no program beyond the single frame's.
"""

import concurrent.futures
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ._runtime_errors import RUNTIME_ERRORS, finished, readable

#: Faces in the frames of one chunk of an eager batch on the CPU.
CHUNK_FACES = 32_768


def chunks(n_frames: int, n_faces: int, threads: int, chunk_faces: int = CHUNK_FACES):
    """`(k, c)`: an eager batch of `n_frames` runs as `k` chunks of `c` frames (the last one
    padded), `c <= max(1, chunk_faces // n_faces)` and `k >= min(n_frames, threads)`; `k` is
    the multiple of `threads` that this size needs, less any chunks that would be all padding."""
    most = max(1, chunk_faces // n_faces)
    c = -(-n_frames // (threads * -(-n_frames // (threads * most))))
    return -(-n_frames // c), c


def in_chunks(
    run: Callable,
    arrays: list,
    t: np.ndarray,
    n_faces: int,
    pool: Callable[[], concurrent.futures.ThreadPoolExecutor],
    threads: int,
    join: Callable,
    chunk_faces: int = CHUNK_FACES,
    by_frame: bool = False,
):
    """The frames of the times `t` (1-D), `run(arrays, ts)` on chunks of them in the threads of
    `pool()` (made only when there are two chunks or more), joined by `join(frames, T)` (a
    compiled `concatenate`). With `by_frame` (`run` of a 1-D `t` is the `vmap` of `run` over
    its times), a chunk of one frame is `run(arrays, t[i])`, of a scalar `t`. A run-time error
    of a chunk is raised readably, naming the chunk's frames."""
    T = t.shape[0]
    k, c = chunks(T, n_faces, threads, chunk_faces)
    single = by_frame and c == 1
    if k == 1 and not single:
        return finished(run(arrays, t))
    padded = np.concatenate([t, np.repeat(t[-1:], k * c - T)]).reshape(k, c)
    if single:
        padded = padded[:, 0]

    def one(i: int):
        try:
            return jax.block_until_ready(run(arrays, padded[i]))
        except RUNTIME_ERRORS as err:
            raise readable(err, t[i * c : (i + 1) * c], i * c, chunk=True) from None

    frames = [one(0)] if k == 1 else list(pool().map(one, range(k)))
    return join(frames, T, single)


def concatenate(frames: list, T: int, stack: bool = False):
    """The first `T` frames of the chunks `frames`, or with `stack` the `T` single frames
    `frames` (compiled with `T` and `stack` static: one dispatch)."""
    join = jnp.stack if stack else jnp.concatenate
    return jax.tree.map(lambda *xs: join(xs)[:T], *frames)
