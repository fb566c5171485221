"""The store of traced frame programs (`jaxinterp._program_store`): what its key covers and
what it refuses to store. (That a second process loads them: `tests/test_cache.py`.)"""

import jax
import numpy as np
from meshes import disk, disk_pair, normalize, smooth_deformation

import jaxinterp as ji
from jaxinterp import _interpolate
from jaxinterp._program_store import ProgramStore


def _key(store, interp, fn=_interpolate._frames_eager, t=np.float64(0.5), options=None):
    leaves, treedef = jax.tree.flatten(interp)
    arrays = [x for x in leaves if isinstance(x, jax.Array)]
    static = [x for x in leaves if not isinstance(x, jax.Array)]
    avals = [(np.shape(x), str(x.dtype)) for x in (t, *arrays)]
    return store.key(fn, treedef, static, avals, options, "raise")


def test_the_key_covers_the_structure_shapes_and_options(tmp_path):
    store = ProgramStore(tmp_path)
    V0, V1, F = disk_pair()
    lscm = ji.Interpolator(V0, V1, F, realize="lscm", programs=ji.Programs(padding=None))
    key = _key(store, lscm)
    G = disk(4)[1]
    U0 = normalize(disk(4)[0], G)
    assert key is not None and key == _key(store, lscm)
    # the same size and options, other vertices: the same program
    moved = ji.Interpolator(V0 * 2, V1 + 1, F, realize="lscm", programs=ji.Programs(padding=None))
    assert _key(store, moved) == key
    others = [
        _key(store, lscm, t=np.zeros(3)),  # a batch
        _key(store, lscm, t=np.float32(0.5)),  # another dtype
        _key(store, lscm, options={"xla_cpu_use_fusion_emitters": False}),
        _key(store, lscm, fn=_interpolate._frames),
        _key(store, ji.Interpolator(V0, V1, F, realize="arap", programs=lscm.programs)),
        _key(store, ji.Interpolator(V0, V1, F, blend="linear", programs=lscm.programs)),
        _key(store, ji.Interpolator(V0, V1, F, realize=ji.LSCM(solver=ji.CG(rtol=1e-9)))),
        _key(store, ji.Interpolator(V0, V1, F, realize=ji.LSCM(solver=ji.CG(max_steps=7)))),
        _key(store, ji.Interpolator(U0, smooth_deformation(U0, G), G, programs=lscm.programs)),
    ]
    assert len({key, *others}) == len(others) + 1


class _Mine(ji.LSCM):
    """A realization defined outside the package: its code is not in the key."""

    names = ()


def test_what_the_key_cannot_cover_is_not_stored(tmp_path):
    store = ProgramStore(tmp_path)
    V0, V1, F = disk_pair()
    interp = ji.Interpolator(V0, V1, F, realize=_Mine())
    assert _key(store, interp) is None
    assert _key(store, ji.Interpolator(V0, V1, F), fn=lambda i, t: i(t)) is None
    (tmp_path / "x.pkl").write_bytes(b"garbage")
    assert store.load("x") is None and store.load("absent") is None
