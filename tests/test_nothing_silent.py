"""Hostile inputs of issue "Nothing silent" against the library: each was handled silently
(a NaN frame called converged, garbage scored as no error, digits lost to a translation, an
option accepted that fails later) and must now raise, naming the argument, the value and the
range, or give the right answer. One test per row of `docs/errors.md` added for them."""

import os
import subprocess
import sys
import textwrap

import equinox as eqx
import jax
import jax.numpy as jnp
import meshes
import numpy as np
import pytest

import jaxinterp as ji
from jaxinterp import _interpolate


@pytest.fixture(scope="module")
def grid_pair():
    """The mild 32-face grid pair of the issue (a 5 x 5 grid, a smooth deformation)."""
    V, F = meshes.grid(5)
    return V, meshes.smooth_deformation(V, F, strength=0.5), F


# ------------------------------------------------------------------------------------------------
# 1. No non-finite frame reported converged; log blending's extrapolation range


@pytest.mark.parametrize("realize", ["lscm", "baxter"])
@pytest.mark.parametrize("t", [-1000.0, -200.0, 1000.0])
def test_log_extrapolation_past_its_range_is_refused(grid_pair, realize, t):
    V0, V1, F = grid_pair
    interp = ji.Interpolator(V0, V1, F, realize=realize)
    lo, hi = interp.t_range()
    assert -np.inf < lo < -10 and 10 < hi < np.inf
    with pytest.raises(ValueError, match=rf"t = {t:g} is outside \(-\S+, \S+\), the range of t"):
        interp.solve(t)


def test_log_extrapolation_inside_its_range_is_finite(grid_pair):
    V0, V1, F = grid_pair
    interp = ji.Interpolator(V0, V1, F, realize="lscm")
    lo, hi = interp.t_range()
    frame = interp.solve(np.array([0.5 * lo, 0.5 * hi]))
    assert np.all(np.isfinite(np.asarray(frame.vertices)))
    assert np.all(np.asarray(frame.stats["converged"]))


def test_traced_log_extrapolation_past_its_range_raises(grid_pair):
    V0, V1, F = grid_pair
    interp = ji.Interpolator(V0, V1, F, realize="lscm")
    with pytest.raises(eqx.EquinoxRuntimeError, match="log blending is representable"):
        eqx.filter_jit(lambda t: interp(t))(jnp.asarray(1000.0))


def test_a_non_finite_frame_is_never_converged():
    X = jnp.full((4, 2), jnp.nan)
    quiet = ji.LSCM(solver=ji.CG(throw=False))
    _, stats = _interpolate._check_finite(quiet, X, {"converged": jnp.asarray(True)})
    assert not bool(stats["converged"])
    loud = ji.LSCM(solver=ji.CG())
    run = eqx.filter_jit(lambda X: _interpolate._check_finite(loud, X, {"converged": True})[0])
    with pytest.raises(eqx.EquinoxRuntimeError, match="the frame has NaN or Inf vertices"):
        run(X)


# ------------------------------------------------------------------------------------------------
# 2. Measures refuse garbage


def test_measures_refuse_nan_frames_wrong_sizes_and_faces_out_of_range(grid_pair):
    V0, V1, F = grid_pair
    Vt = V0.copy()
    Vt[3] = np.nan
    with pytest.raises(ValueError, match=r"Vt: 1 vertices have NaN or Inf coordinates: vertic"):
        ji.distortion_error(V0, V1, Vt, F)
    with pytest.raises(ValueError, match=r"V: 1 vertices have NaN"):
        ji.flipped_faces(Vt, F)
    with pytest.raises(ValueError, match=r"Vt has 24 vertices but V0 has 25"):
        ji.distortion_error(V0, V1, V0[:-1], F)
    bad = F.copy()
    bad[2, 1] = 99
    with pytest.raises(ValueError, match=r"F: 1 faces have vertex indices out of range \[0, 25"):
        ji.distortion_error(V0, V1, V0, bad)
    with pytest.raises(ValueError, match=r"out of range \[0, 25\): faces \[2\]"):
        ji.flipped_faces(V0, bad)
    with pytest.raises(eqx.EquinoxRuntimeError, match="Vt has NaN or Inf vertices"):
        eqx.filter_jit(ji.distortion_error)(V0, V1, jnp.asarray(Vt), F)


# ------------------------------------------------------------------------------------------------
# 3. Frames independent of translation and of the power-of-two working scale


REALIZATIONS = ["lscm", "baxter", ji.LocalGlobal(rtol=1e-12), "aeap", "bff", "cetm"]


@pytest.mark.parametrize("realize", REALIZATIONS, ids=lambda r: str(r)[:12])
def test_frames_are_independent_of_translation_and_scale(grid_pair, realize):
    V0, V1, F = grid_pair
    ts = np.array([0.0, 1.3])
    size = np.ptp(V0, axis=0).max()
    for shift in (1e10,):
        W0, W1 = V0 + shift, V1 - shift / 2
        U0, U1 = W0 - shift, W1 + shift / 2  # exact: the inputs as represented, at the origin
        ref = np.asarray(ji.Interpolator(U0, U1, F, realize=realize)(ts))
        X = np.asarray(ji.Interpolator(W0, W1, F, realize=realize)(ts))
        move = ((1 - ts) * shift - ts * shift / 2)[:, None, None]
        # the last addition of the centre rounds to its ulp; nothing else may depend on it
        tol = 1e-10 * size + 4 * np.finfo(float).eps * shift
        np.testing.assert_allclose(X - move, ref, rtol=0, atol=tol, err_msg=f"shift {shift:g}")
    for k in (70,):  # beyond the working range: the working scale divides
        X = np.asarray(ji.Interpolator(V0 * 2.0**k, V1 * 2.0**k, F, realize=realize)(ts))
        ref = np.asarray(ji.Interpolator(V0, V1, F, realize=realize)(ts)) * 2.0**k
        np.testing.assert_allclose(X, ref, rtol=0, atol=1e-10 * size * 2.0**k)


@pytest.mark.slow
def test_horse_far_from_the_origin_keeps_its_shape():
    V0, V1, F = meshes.real("horse")
    shift = 1e10
    W0, W1 = V0 + shift, V1 + shift
    U0, U1 = W0 - shift, W1 - shift
    X = np.asarray(ji.Interpolator(W0, W1, F, realize="lscm")(0.0))
    _, D = ji.distortion_error(U0, U1, X - shift, F)
    assert np.abs(D).max() < 1e-9  # was 0.43 (the issue), 0.13 before centring here
    np.testing.assert_allclose(X - shift, U0, rtol=0, atol=4 * np.finfo(float).eps * shift)


# ------------------------------------------------------------------------------------------------
# 6. The batch dispatcher does not swallow an interrupt


def test_dispatch_does_not_swallow_an_interrupt(grid_pair, monkeypatch):
    V0, V1, F = grid_pair

    def compiled(*args):
        def run(arrays, t):
            raise RuntimeError("INTERNAL: CpuCallback error: KeyboardInterrupt")

        return run

    from jaxinterp import _programs

    monkeypatch.setattr(_programs, "_compile", compiled)
    interp = ji.Interpolator(V0, V1, F, realize="lscm", programs=ji.Programs())
    with pytest.raises(KeyboardInterrupt):
        interp(0.5)  # before: caught, computed again, returned
    with pytest.raises(KeyboardInterrupt):
        interp(np.array([0.2, 0.5]))  # a batch too


# ------------------------------------------------------------------------------------------------
# 8. float32 is refused, where it cannot serve, when the interpolator is built


def test_float32_is_refused_where_it_cannot_serve():
    code = textwrap.dedent(
        """
        import numpy as np, jaxinterp as ji
        V = np.array([[0., 0.], [1., 0.], [0., 1.], [1., 1.]]); F = np.array([[0, 1, 2], [1, 3, 2]])
        cases = {
            "lscm": "lscm", "baxter": "baxter", "arap": "arap", "bff": "bff", "cetm": "cetm",
            "aeap": "aeap", "cg": ji.LSCM(solver=ji.CG()), "bff-cg": ji.BFF(solver=ji.CG()),
            "cetm-atol": ji.CETM(atol=1e-10), "cetm-loose": ji.CETM(atol=1e-4),
        }
        for name, realize in cases.items():
            try:
                ji.Interpolator(V, V * 1.1, F, realize=realize)
                print(name, "accepted")
            except ValueError as err:
                print(name, "refused", "jax_enable_x64" in str(err), str(err))
        """
    )
    env = dict(os.environ, JAX_ENABLE_X64="0", JAX_PLATFORMS="cpu")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    lines = {line.split()[0]: line for line in proc.stdout.splitlines() if line.strip()}
    # supported in float32 (tests/test_float32.py), also with tolerances float32 reaches
    for name in ("lscm", "baxter", "bff", "cetm", "cetm-loose"):
        assert lines[name] == f"{name} accepted", lines[name]
    reasons = {  # each refusal says to enable x64 and why
        "aeap": "fixed points are not isolated",
        "arap": "the iteration contracts so slowly",
        "cg": "conjugate gradients run in float32",
        "bff-cg": "conjugate gradients run in float32",
        "cetm-atol": "atol=1e-10 (radians) is below what Newton reaches in float32",
    }
    for name, reason in reasons.items():
        assert lines[name].startswith(f"{name} refused True"), lines[name]
        assert reason in lines[name], lines[name]


# ------------------------------------------------------------------------------------------------
# 9. Readers: byte-order marks, UTF-16, binary


def test_obj_with_a_utf8_byte_order_mark_keeps_its_first_vertex(tmp_path):
    V, F = meshes.grid(3)
    ji.save_mesh(tmp_path / "a.obj", V, F)
    (tmp_path / "bom.obj").write_bytes(b"\xef\xbb\xbf" + (tmp_path / "a.obj").read_bytes())
    mesh = ji.load_mesh(tmp_path / "bom.obj")
    np.testing.assert_array_equal(mesh.vertices, ji.load_mesh(tmp_path / "a.obj").vertices)


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-32", "nul", "binary"])
def test_utf16_and_binary_files_are_not_obj_files(tmp_path, encoding):
    V, F = meshes.grid(3)
    ji.save_mesh(tmp_path / "a.obj", V, F)
    text = (tmp_path / "a.obj").read_text()
    data = {
        "nul": b"\0" * 64,
        "binary": bytes(np.random.default_rng(0).integers(1, 256, 300, dtype=np.uint8)),
    }.get(encoding) or text.encode(encoding)
    (tmp_path / "m.obj").write_bytes(data)
    with pytest.raises(ji.MeshFormatError, match=r"not an OBJ file"):
        ji.load_mesh_raw(tmp_path / "m.obj")


def test_one_planarity_rule_for_the_cli_and_load_mesh(tmp_path):
    from jaxinterp._cli._inputs import InputError, _load_raw

    V, F = meshes.grid(3)
    V3 = np.concatenate([V * 1e-8, (0.05e-8 * V[:, :1])], axis=1)  # 1e-8 wide, z varies by 5%
    ji.save_mesh(tmp_path / "tilted.obj", V3, F)
    with pytest.raises(ValueError, match="not planar"):
        ji.load_mesh(tmp_path / "tilted.obj")
    with pytest.raises(InputError, match="not planar"):
        _load_raw(tmp_path / "tilted.obj", "source")


# ------------------------------------------------------------------------------------------------
# 11. Options validated when they are built


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: ji.LocalGlobal(rtol=float("nan")), r"LocalGlobal rtol must be a finite number"),
        (lambda: ji.LocalGlobal(rtol=-1.0), r"LocalGlobal rtol must be a finite number >= 0"),
        (lambda: ji.LocalGlobal(max_steps=-1), r"LocalGlobal max_steps must be an integer >= 1"),
        (lambda: ji.CG(max_steps=1.5), r"CG max_steps must be an integer >= 1, got 1.5"),
        (lambda: ji.CG(atol=float("inf")), r"CG atol must be a finite number >= 0, got inf"),
        (lambda: ji.Cholesky(cache_size=-1), r"Cholesky cache_size must be an integer >= 1"),
        (lambda: ji.CETM(max_steps=0), r"CETM max_steps must be an integer >= 1, got 0"),
        (lambda: ji.Anchors(vertex=0.5, edge=(0, 1)), r"Anchors needs an integer vertex"),
        (lambda: ji.Anchors(vertex=0, edge=(0, 1.0)), r"Anchors needs an integer vertex"),
    ],
    ids=[
        "lg-rtol-nan", "lg-rtol-neg", "lg-max-steps", "cg-max-steps-float", "cg-atol-inf",
        "cholesky-cache", "cetm-max-steps", "anchors-float-vertex", "anchors-float-edge",
    ],
)  # fmt: skip
def test_options_are_checked_when_built(make, match):
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize("t", ["0.5", b"0.5", ["0.5"], 0.5 + 0j])
def test_t_as_a_string_is_refused(grid_pair, t):
    V0, V1, F = grid_pair
    interp = ji.Interpolator(V0, V1, F, realize="lscm")
    with pytest.raises(ValueError, match=r"t must be a real number or a 1-D array of them"):
        interp(t)


def test_anchors_of_a_batch_are_still_accepted(grid_pair):
    V0, V1, F = grid_pair
    X = ji.Interpolator(V0, V1, F, realize="lscm", align=ji.Anchors(np.int64(0), (0, 4)))(1.0)
    np.testing.assert_allclose(X, V1, atol=1e-9)


_ = jax


# ------------------------------------------------------------------------------------------------
# Properties (hypothesis; few examples: every one reuses the compiled frames)

from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

FEW = settings(max_examples=5, deadline=None, suppress_health_check=list(HealthCheck))


@pytest.fixture(scope="module")
def lscm_interp(grid_pair):
    V0, V1, F = grid_pair
    return ji.Interpolator(V0, V1, F, realize="lscm")


@FEW
@given(u=st.floats(-3.0, 3.0))
def test_property_log_t_is_refused_or_gives_a_finite_converged_frame(lscm_interp, u):
    lo, hi = lscm_interp.t_range()
    t = u * (hi if u > 0 else -lo)  # up to three times past the range, either side
    if not lo < t < hi:
        with pytest.raises(ValueError, match="is outside"):
            lscm_interp.solve(t)
        return
    frame = lscm_interp.solve(t)
    assert np.all(np.isfinite(np.asarray(frame.vertices))) and bool(frame.stats["converged"])


@FEW
@given(
    shift=st.tuples(st.floats(-1e10, 1e10), st.floats(-1e10, 1e10)),
    k=st.integers(-90, 90),
)
def test_property_frames_follow_translations_and_scales(grid_pair, lscm_interp, shift, k):
    V0, V1, F = grid_pair
    a = np.asarray(shift)
    W0, W1 = (V0 + a) * 2.0**k, (V1 + a) * 2.0**k
    U0, U1 = W0 - a * 2.0**k, W1 - a * 2.0**k  # the shapes as represented, at the origin
    t = 0.7
    X = np.asarray(ji.Interpolator(W0, W1, F, realize="lscm")(t))
    ref = np.asarray(ji.Interpolator(U0, U1, F, realize="lscm")(t))
    size = np.ptp(U0, axis=0).max()
    tol = 1e-10 * size + 4 * np.finfo(float).eps * np.abs(a * 2.0**k).max()
    np.testing.assert_allclose(X - a * 2.0**k, ref, rtol=0, atol=tol)


_OBJ = "v 0 0\nv 1 0\nv 0 1\nf 1 2 3\n"


@settings(max_examples=40, deadline=None)
@given(
    encoding=st.sampled_from(["utf-8", "utf-8-sig", "utf-16", "utf-32", "utf-16-be"]),
    junk=st.binary(max_size=64),
    where=st.sampled_from(["none", "before", "after"]),
)
def test_property_malformed_files_are_refused_as_mesh_errors(
    tmp_path_factory, encoding, junk, where
):
    data = _OBJ.encode(encoding)
    data = {"none": data, "before": junk + data, "after": data + junk}[where]
    path = tmp_path_factory.mktemp("m") / "m.obj"
    path.write_bytes(data)
    try:
        V, F = ji.load_mesh_raw(path)
    except ji.MeshFormatError:
        return
    except ValueError:
        return
    # what loads is the triangle itself: a BOM never costs the first vertex
    assert F.shape[0] >= 1 and V.shape[0] >= 3
    if where == "none":
        assert encoding in ("utf-8", "utf-8-sig")
        np.testing.assert_array_equal(V[:3, :2], [[0, 0], [1, 0], [0, 1]])
