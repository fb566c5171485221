"""Fuzz tests of the mesh readers: random and mutated OBJ/OFF bytes.

Every input either loads as a valid mesh or is refused with the library's own error
(`jaxinterp.MeshFormatError` for a malformed file, `ValueError` for a well-formed file holding an
invalid mesh): never another exception type, a hang or a crash. Inputs are bounded in size and
every example runs under a hard time limit (`signal.setitimer`), so a hang fails the example
instead of stalling the suite. The whole module runs in a few seconds; set
`JAXINTERP_FUZZ_EXAMPLES` (default 250 per test) for a longer hunt.
"""

import contextlib
import os
import pathlib
import signal
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings, strategies as st

import jaxinterp as ji

MAX_BYTES = 4096  # inputs are bounded so that one example cannot take long by its size alone
TIME_LIMIT = 2.0  # seconds per example (parsing a few kB takes well under 10 ms)

SETTINGS = settings(
    max_examples=int(os.environ.get("JAXINTERP_FUZZ_EXAMPLES", "250")),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


def _valid_texts() -> dict[str, str]:
    """A 3 x 3 vertex grid (8 faces) as OBJ and as OFF text."""
    x, y = np.meshgrid(np.arange(3.0), np.arange(3.0))
    V = np.stack([x.ravel(), y.ravel()], axis=1) * 0.5
    F = []
    for j in range(2):
        for i in range(2):
            a = 3 * j + i
            F += [[a, a + 1, a + 4], [a, a + 4, a + 3]]
    F = np.asarray(F)
    obj = "# grid\n" + "".join(f"v {float(p[0])!r} {float(p[1])!r} 0\n" for p in V)
    obj += "".join(f"f {f[0] + 1} {f[1] + 1} {f[2] + 1}\n" for f in F)
    off = f"OFF\n{len(V)} {len(F)} 0\n" + "".join(f"{float(p[0])!r} {float(p[1])!r} 0\n" for p in V)
    off += "".join(f"3 {f[0]} {f[1]} {f[2]}\n" for f in F)
    return {".obj": obj, ".off": off}


VALID = _valid_texts()

# Tokens inserted into valid files: numbers at and past the limits of float64 and int64, negative
# and zero indices, keywords out of place, separators, and bytes that are not text.
TOKENS = [
    "nan", "NaN", "inf", "-inf", "1e308", "-1e308", "1e309", "1e-320", "4.9e-324", "0", "-0",
    "-1", "-2", "-4", "-99999", "99999", "9223372036854775807", "2147483648", "3.5", "1e3",
    "0x10", "1_0", "v", "f", "OFF", "3", "4", "#", "/", "//", "1/2/3", "\n", "\r\n", "\t", " ",
    "\x00", "\xff", "é", "٣", "v 1 2 3 4 5", "f 1 2 3 4", "f 1 1 1", "3 0 0 0", "4 0 1 2 3",
]  # fmt: skip


class _Timeout(Exception):
    pass


@contextlib.contextmanager
def time_limit(seconds: float):
    """Raise `_Timeout` in the main thread when the block runs longer than `seconds`."""

    def handler(signum, frame):
        raise _Timeout(f"took longer than {seconds} s")

    old = signal.signal(signal.SIGALRM, handler)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def check_valid(mesh: ji.Mesh) -> None:
    """What `load_mesh` promises of a mesh it returns."""
    V, F = mesh.vertices, mesh.faces
    assert V.dtype == np.float64 and V.ndim == 2 and V.shape[1] == 2
    assert F.dtype == np.int32 and F.ndim == 2 and F.shape[1] == 3 and F.shape[0] > 0
    assert np.all(np.isfinite(V))
    assert F.min() >= 0 and F.max() < V.shape[0]
    assert np.all(ji.signed_areas(V, F) > 0)  # counter-clockwise, not degenerate


def load_or_refuse(path: pathlib.Path, data: bytes) -> str:
    """Write `data` to `path`, load it; `"ok"` or the name of the library error it raised."""
    path.write_bytes(data[:MAX_BYTES])
    with time_limit(TIME_LIMIT), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # overflow in areas of huge coordinates
        try:
            V, F = ji.load_mesh_raw(path)
        except ji.MeshFormatError as err:
            assert str(path) in str(err)
            return "MeshFormatError"
        assert V.dtype == np.float64 and V.ndim == 2 and V.shape[1] in (2, 3)
        assert F.ndim == 2 and F.shape[1] == 3 and np.issubdtype(F.dtype, np.integer)
        if F.size:
            assert F.min() >= 0 and F.max() < V.shape[0]
        try:
            mesh = ji.load_mesh(path)
        except ji.MeshFormatError:
            raise AssertionError("load_mesh refused a file that load_mesh_raw read") from None
        except ValueError as err:
            assert str(path) in str(err)  # the message names the file
            return "ValueError"
    check_valid(mesh)
    return "ok"


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> pathlib.Path:
    return tmp_path_factory.mktemp("fuzz")


def test_valid_files_load(folder):
    for suffix, text in VALID.items():
        assert load_or_refuse(folder / f"valid{suffix}", text.encode()) == "ok"


# ------------------------------------------------------------------------------------------------
# Random bytes


@SETTINGS
@given(data=st.binary(max_size=MAX_BYTES), suffix=st.sampled_from([".obj", ".off"]))
@example(data=b"", suffix=".obj")
@example(data=b"", suffix=".off")
@example(data=b"OFF\n", suffix=".off")
@example(data=b"\x00" * 64, suffix=".obj")
def test_random_bytes(folder, data, suffix):
    load_or_refuse(folder / f"random{suffix}", data)


# Random text made of the files' own vocabulary reaches deeper than random bytes.
_WORDS = st.sampled_from(TOKENS + ["v 0 0", "v 1 0", "v 0 1", "f 1 2 3", "3 0 1 2", "1 0 0"])


@SETTINGS
@given(words=st.lists(_WORDS, max_size=120), suffix=st.sampled_from([".obj", ".off"]))
def test_random_token_soup(folder, words, suffix):
    text = " ".join(words)
    if suffix == ".off":
        text = "OFF\n" + text
    load_or_refuse(folder / f"soup{suffix}", text.encode("utf-8", "surrogatepass"))


# ------------------------------------------------------------------------------------------------
# Mutations of a valid file


@st.composite
def mutated(draw):
    suffix = draw(st.sampled_from([".obj", ".off"]))
    data = bytearray(VALID[suffix].encode())
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(
            st.sampled_from(["truncate", "flip", "insert", "delete", "replace", "duplicate"])
        )
        n = len(data)
        pos = draw(st.integers(0, max(n - 1, 0)))
        if kind == "truncate":
            del data[pos:]
        elif kind == "flip" and n:
            data[pos] ^= draw(st.integers(1, 255))
        elif kind == "insert":
            token = draw(st.sampled_from(TOKENS)).encode()
            data[pos:pos] = b" " + token + b" "
        elif kind == "delete":
            del data[pos : pos + draw(st.integers(1, 16))]
        elif kind == "replace":
            # replace one whitespace-separated word by a token (a number by "nan", "-1", ...)
            words = bytes(data).split(b" ")
            k = draw(st.integers(0, len(words) - 1))
            words[k] = draw(st.sampled_from(TOKENS)).encode()
            data = bytearray(b" ".join(words))
        elif kind == "duplicate":
            lines = bytes(data).split(b"\n")
            k = draw(st.integers(0, len(lines) - 1))
            lines.insert(k, lines[k])
            data = bytearray(b"\n".join(lines))
    return suffix, bytes(data[:MAX_BYTES])


@SETTINGS
@given(case=mutated())
@example(case=(".obj", VALID[".obj"].replace("f 1 2 5", "f 1 2 -5").encode()))
@example(case=(".obj", VALID[".obj"].replace("v 0.0 0.0", "v nan 0.0").encode()))
@example(case=(".off", VALID[".off"].replace("3 0 1 4", "3 0 1 -1").encode()))
@example(case=(".off", VALID[".off"][:-20].encode()))
@example(case=(".obj", VALID[".obj"].replace("v 0.5 0.0", "v 1e308 0.0").encode()))
def test_mutated_valid_files(folder, case):
    suffix, data = case
    load_or_refuse(folder / f"mutated{suffix}", data)


# ------------------------------------------------------------------------------------------------
# Found by the fuzzer: an index beyond int64 once escaped as OverflowError


def test_obj_face_index_beyond_int64(folder):
    text = "v 0 0\nv 1 0\nv 0 1\nf 1 2 99999999999999999999\n"
    assert load_or_refuse(folder / "big.obj", text.encode()) == "MeshFormatError"
