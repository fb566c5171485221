"""A realization defined outside jaxinterp is a plug-in: a subclass of `AbstractRealization` with
its names and its memory model works by name through `Interpolator`, the command line and the
memory checks, like the built-in ones.

The toy realization moves every vertex linearly, `(1 - t) V0 + t V1`, so its frames have an
independent reference. Its class lives only as long as the `toy` fixture: the names are taken
back at teardown, so no other test sees it in the registry."""

import json
from typing import ClassVar

import meshes
import numpy as np
import pytest

import jaxinterp as ji
from jaxinterp._cli import main
from jaxinterp._cli._realize_names import declared_names
from jaxinterp.realize import AbstractRealization, realization, registry
from jaxinterp.solve import InsufficientMemoryError, MemoryModel, estimate_memory
from jaxinterp.solve._memory import ENV_LIMIT, check_interpolation_memory

NAME = "toy-linear-plugin"  # unique: no built-in realization or other test uses it

MODEL = MemoryModel("toy", fixed=1e6, per_face=100.0, per_batched_frame=10.0, factors=0.0)


def _define_toy() -> type[AbstractRealization]:
    class ToyLinear(AbstractRealization):
        """Linear vertex interpolation (no blending): a frame is `(1 - t) V0 + t V1`."""

        names: ClassVar[tuple[str, ...]] = (NAME,)

        def memory_model(self) -> MemoryModel:
            return MODEL

        def __call__(self, interp, t):
            return (1 - t) * interp.V0 + t * interp.V1, {}

    return ToyLinear


@pytest.fixture(scope="module")
def toy():
    cls = _define_toy()
    yield cls
    del cls.names  # back to the base class's (): out of the registry for the tests after these
    assert NAME not in registry()


@pytest.fixture(scope="module")
def pair():
    V0, F = meshes.disk(3)
    return V0, meshes.smooth_deformation(V0, F), F


def _edge_lengths(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    return np.linalg.norm(V[F] - V[np.roll(F, -1, axis=1)], axis=-1)


def test_the_registry_knows_the_plugin_by_name(toy, pair):
    assert registry()[NAME] is toy
    assert isinstance(realization(NAME), toy)
    with pytest.raises(ValueError, match=rf"realize must be one of \(.*'{NAME}'.*\)") as info:
        realization("no-such-realization")
    for builtin in ("lscm", "arap", "aeap", "baxter", "bff", "cetm"):
        assert repr(builtin) in str(info.value)
    # a soup realization is a declared capability, which the toy does not declare
    V0, V1, F = pair
    match = r"soup or edge-length realization \(one of \('aeap', 'arap', 'bff', 'cetm', 'lscm'\)"
    with pytest.raises(ValueError, match=match):
        ji.PoseBlend(np.stack([V0, V1]), F, realize=NAME)


def test_a_class_defined_again_replaces_itself_and_a_clash_is_refused(toy):
    again = _define_toy()  # the same module and qualified name: a module reloaded
    try:
        assert registry()[NAME] is again
    finally:
        del again.names
    assert registry()[NAME] is toy

    class Other(AbstractRealization):
        names: ClassVar[tuple[str, ...]] = (NAME,)

    try:
        with pytest.raises(ValueError, match=rf"two realizations are named '{NAME}'"):
            registry()
    finally:
        del Other.names
    assert registry()[NAME] is toy


def test_interpolator_by_name(toy, pair):
    V0, V1, F = pair
    interp = ji.Interpolator(V0, V1, F, realize=NAME)
    assert isinstance(interp.realization, toy)
    X = np.asarray(interp(np.array([0.0, 0.5, 1.0])))
    np.testing.assert_allclose(X[0], V0, atol=1e-12)
    np.testing.assert_allclose(X[2], V1, atol=1e-12)
    # the middle frame is the linear midpoint up to the rigid motion of the alignment rule
    mid = 0.5 * (V0 + V1)
    np.testing.assert_allclose(_edge_lengths(X[1], F), _edge_lengths(mid, F), rtol=1e-12)


def test_the_memory_checks_use_its_model(toy, pair, monkeypatch):
    V0, V1, F = pair
    nv, nf = len(V0), len(F)
    n = max(nf, 2 * nv)
    # A + n (B + C (batch - 1)); no factor cache (no linear solver): D plays no part
    by_hand = int(1e6 + n * (100.0 + 10.0 * (4 - 1)))
    assert estimate_memory(nv, nf, toy(), 8, batch=4) == by_hand
    assert estimate_memory(nv, nf, toy(), 8, batch=4) == estimate_memory(nv, nf, MODEL, 8, batch=4)
    with pytest.raises(InsufficientMemoryError, match=rf"\(toy of {nf} faces and {nv} vertices"):
        check_interpolation_memory(nv, nf, toy(), 8, batch=4, available=by_hand - 1)
    one = estimate_memory(nv, nf, toy())
    assert one < estimate_memory(nv, nf, "lscm") / 10
    # the interpolator's check, by name: room for the toy's one frame, not a byte more
    monkeypatch.setenv(ENV_LIMIT, str(one))
    ji.Interpolator(V0, V1, F, realize=NAME)
    with pytest.raises(InsufficientMemoryError):  # LSCM's model needs far more
        ji.Interpolator(V0, V1, F, realize="lscm")
    monkeypatch.setenv(ENV_LIMIT, str(one - 1))
    with pytest.raises(InsufficientMemoryError) as info:
        ji.Interpolator(V0, V1, F, realize=NAME)
    assert info.value.needed == one


def test_command_line_by_name(toy, pair, tmp_path, capsys, monkeypatch):
    V0, V1, F = pair
    ji.save_mesh(tmp_path / "a.obj", V0, F)
    ji.save_mesh(tmp_path / "b.obj", V1, F)
    with pytest.raises(SystemExit) as exit:
        main(["interpolate", "--help"])
    assert exit.value.code == 0
    assert NAME in capsys.readouterr().out  # offered among the choices
    out = tmp_path / "o"
    argv = ["interpolate", str(tmp_path / "a.obj"), str(tmp_path / "b.obj"), "--out", str(out)]
    argv += ["--frames", "3", "--realize", NAME, "--no-figures", "--no-animation"]
    # the whole run's memory check uses the toy's model (3 frames, --batch 8: one call)
    monkeypatch.setenv(ENV_LIMIT, "1000")
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "the interpolation (toy of " in err and "vertices, 3 frames)" in err
    assert not out.exists()
    monkeypatch.delenv(ENV_LIMIT)
    assert main(argv) == 0
    X = np.asarray(ji.load_mesh(out / "frame_001.obj").vertices)
    mid = 0.5 * (V0 + V1)
    np.testing.assert_allclose(_edge_lengths(X[:, :2], F), _edge_lengths(mid, F), rtol=1e-6)
    report = json.loads((out / "report.json").read_text())
    assert NAME in json.dumps(report)


def test_the_built_in_names_are_read_without_importing_them():
    # `--help` offers the names declared in the sources of jaxinterp/realize/ (no JAX import):
    # exactly those of the built-in classes in the registry
    builtin = {n for n, cls in registry().items() if cls.__module__.startswith("jaxinterp.")}
    assert set(declared_names()) == builtin
    assert {"lscm", "arap", "aeap", "baxter", "bff", "cetm"} <= builtin
