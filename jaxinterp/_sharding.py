"""The frames of a 1-D `t` sharded over several devices.

A 1-D `jax.sharding.Mesh` over the frame axis and `jax.shard_map`: each device solves its share
of the frames (the times padded to a multiple of the device count with copies of the last), the
interpolator replicated. The result is the same as on one device.
"""

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def check_host_callbacks(realization: Any, devices: tuple) -> None:
    """Refuses a sharding that deadlocks: the host solver's callbacks on several CPU devices
    (each device's callback waits for a transfer to the first CPU device, which is blocked in its
    own callback: seen for LSCM from ~10k faces, and for Local/Global at 2k faces even with
    `jax_cpu_enable_async_dispatch` off)."""
    solvers = realization.solvers()
    if (
        len(devices) > 1
        and all(d.platform == "cpu" for d in devices)
        and any(s.on_host for s in solvers)
    ):
        raise ValueError(
            "devices: sharding frames over several CPU devices with the host solver "
            "(jaxinterp.Cholesky) deadlocks XLA's CPU runtime (the devices' host callbacks wait "
            "for each other); use solver=jaxinterp.CG() for it, or one CPU device (a batched "
            "call already factors its frames in parallel threads)"
        )


def solve_sharded(frame: Callable, interp: Any, t: Any, devices: tuple) -> Any:
    """`vmap(frame)(interp, t)` with the frames of the 1-D `t` sharded over `devices`."""
    check_host_callbacks(interp.realization, devices)
    n = len(devices)
    T = t.shape[0]
    padded = jnp.concatenate([t, jnp.broadcast_to(t[-1:], (-T % n,))])
    mesh = Mesh(np.asarray(devices), ("frames",))
    padded = jax.device_put(padded, NamedSharding(mesh, PartitionSpec("frames")))
    out = _sharded(frame, mesh)(interp, padded)
    return jax.tree.map(lambda x: x[:T], out)


def _sharded(frame: Callable, mesh: Mesh) -> Callable:
    @eqx.filter_jit
    def solve(interp, t):
        params, static = eqx.partition(interp, eqx.is_array)
        local = lambda p, ts: jax.vmap(frame, in_axes=(None, 0))(eqx.combine(p, static), ts)
        return jax.shard_map(
            local,
            mesh=mesh,
            in_specs=(PartitionSpec(), PartitionSpec("frames")),
            out_specs=PartitionSpec("frames"),
            check_vma=False,
        )(params, t)

    return solve
