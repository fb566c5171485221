"""A Python function as an XLA FFI custom call on the CPU, without a compiler.

`jax.pure_callback` puts a Python callable into the compiled program, which JAX's persistent
compilation cache then refuses to store. An XLA FFI custom call holds only a target's name: the
program can be stored, and a later process that registers the same name runs it again. The
handler here is a `ctypes.CFUNCTYPE` function implementing XLA's typed FFI C API
(`xla/ffi/api/c_api.h` in `jax.ffi.include_dir()`): `XLA_FFI_Error* handler(XLA_FFI_CallFrame*)`.

XLA calls a handler twice in its life: once when it is registered, with a metadata extension
in the call frame (the handler answers with the API version it implements), then at every
execution (stage `EXECUTE`), with the argument and result buffers. The buffers are read and
written in place as NumPy views. The Python function never lets an exception into XLA: one is
returned as an `XLA_FFI_Error` made by the API's own `XLA_FFI_Error_Create` with its message
(JAX raises it as a `jax.errors.JaxRuntimeError`).

A ctypes callback takes the GIL itself; XLA runs the custom call in a thread that does not hold
it (JAX releases it while a program runs), as it runs a `pure_callback`.
"""

from __future__ import annotations

import ctypes
import threading
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

# XLA_FFI_API_MAJOR, XLA_FFI_API_MINOR of the header the structures below follow.
_API_VERSION = (0, 3)
_EXTENSION_METADATA = 1  # XLA_FFI_Extension_Metadata
_STAGE_EXECUTE = 3  # XLA_FFI_ExecutionStage_EXECUTE
_ERROR_INTERNAL = 13  # XLA_FFI_Error_Code_INTERNAL
#: XLA_FFI_DataType codes of the buffers a handler reads and writes.
DTYPES = {
    1: np.dtype(np.bool_),
    4: np.dtype(np.int32),
    5: np.dtype(np.int64),
    11: np.dtype(np.float32),
    12: np.dtype(np.float64),
}


class _ExtensionBase(ctypes.Structure):
    pass


_ExtensionBase._fields_ = [
    ("struct_size", ctypes.c_size_t),
    ("type", ctypes.c_int),
    ("next", ctypes.POINTER(_ExtensionBase)),
]


class _ApiVersion(ctypes.Structure):
    _fields_ = [
        ("struct_size", ctypes.c_size_t),
        ("extension_start", ctypes.c_void_p),
        ("major_version", ctypes.c_int),
        ("minor_version", ctypes.c_int),
    ]


class _Metadata(ctypes.Structure):
    _fields_ = [
        ("struct_size", ctypes.c_size_t),
        ("api_version", _ApiVersion),
        ("traits", ctypes.c_uint32),
        ("state_type_id", ctypes.c_int64),
    ]


class _MetadataExtension(ctypes.Structure):
    _fields_ = [("extension_base", _ExtensionBase), ("metadata", ctypes.POINTER(_Metadata))]


class _List(ctypes.Structure):
    """`XLA_FFI_Args` and `XLA_FFI_Rets` (the same layout): `size` buffers."""

    _fields_ = [
        ("struct_size", ctypes.c_size_t),
        ("extension_start", ctypes.c_void_p),
        ("size", ctypes.c_int64),
        ("types", ctypes.c_void_p),
        ("items", ctypes.POINTER(ctypes.c_void_p)),
    ]


class _Attrs(ctypes.Structure):
    _fields_ = [
        ("struct_size", ctypes.c_size_t),
        ("extension_start", ctypes.c_void_p),
        ("size", ctypes.c_int64),
        ("types", ctypes.c_void_p),
        ("names", ctypes.c_void_p),
        ("attrs", ctypes.c_void_p),
    ]


class _CallFrame(ctypes.Structure):
    _fields_ = [
        ("struct_size", ctypes.c_size_t),
        ("extension_start", ctypes.POINTER(_ExtensionBase)),
        ("api", ctypes.c_void_p),
        ("ctx", ctypes.c_void_p),
        ("stage", ctypes.c_int),
        ("args", _List),
        ("rets", _List),
        ("attrs", _Attrs),
        ("future", ctypes.c_void_p),
    ]


class _Buffer(ctypes.Structure):
    _fields_ = [
        ("struct_size", ctypes.c_size_t),
        ("extension_start", ctypes.c_void_p),
        ("dtype", ctypes.c_int),
        ("data", ctypes.c_void_p),
        ("rank", ctypes.c_int64),
        ("dims", ctypes.POINTER(ctypes.c_int64)),
    ]


class _ErrorCreateArgs(ctypes.Structure):
    _fields_ = [
        ("struct_size", ctypes.c_size_t),
        ("extension_start", ctypes.c_void_p),
        ("message", ctypes.c_char_p),
        ("errc", ctypes.c_int),
    ]


# XLA_FFI_STRUCT_SIZE: up to the end of the last field, without the trailing padding.
_ERROR_CREATE_ARGS_SIZE = _ErrorCreateArgs.errc.offset + ctypes.sizeof(ctypes.c_int)
_METADATA_SIZE = _Metadata.traits.offset + ctypes.sizeof(ctypes.c_uint32)
_ErrorCreate = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.POINTER(_ErrorCreateArgs))


class _Api(ctypes.Structure):
    """The head of `XLA_FFI_Api`, up to its first function, `XLA_FFI_Error_Create`."""

    _fields_ = [
        ("struct_size", ctypes.c_size_t),
        ("extension_start", ctypes.c_void_p),
        ("api_version", _ApiVersion),
        ("internal_api", ctypes.c_void_p),
        ("error_create", _ErrorCreate),
    ]


_Handler = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.POINTER(_CallFrame))


def _array(pointer: int) -> np.ndarray:
    """The `XLA_FFI_Buffer` at `pointer` as a NumPy view of its memory (row-major)."""
    buf = ctypes.cast(pointer, ctypes.POINTER(_Buffer)).contents
    dtype = DTYPES.get(buf.dtype)
    if dtype is None:
        raise TypeError(f"XLA FFI buffer of unsupported data type {buf.dtype}")
    shape = tuple(int(buf.dims[i]) for i in range(buf.rank))
    size = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if size == 0:
        return np.empty(shape, dtype)
    raw = (ctypes.c_char * size).from_address(buf.data)
    return np.frombuffer(memoryview(raw), dtype=dtype).reshape(shape)


def _error(frame: _CallFrame, message: str) -> int | None:
    """An `XLA_FFI_Error` with `message`, made by the API (which copies the message)."""
    api = ctypes.cast(frame.api, ctypes.POINTER(_Api)).contents
    args = _ErrorCreateArgs(
        _ERROR_CREATE_ARGS_SIZE, None, message.encode("utf-8", "replace"), _ERROR_INTERNAL
    )
    return api.error_create(ctypes.byref(args))


def _metadata(frame: _CallFrame) -> int | None:
    """Answers XLA's metadata query (made when the handler is registered): the API version
    the structures here follow, no traits."""
    ext = ctypes.cast(frame.extension_start, ctypes.POINTER(_MetadataExtension)).contents
    md = ext.metadata.contents
    if md.struct_size < _METADATA_SIZE:
        return _error(frame, f"XLA_FFI_Metadata of size {md.struct_size} < {_METADATA_SIZE}")
    md.api_version = _ApiVersion(ctypes.sizeof(_ApiVersion), None, *_API_VERSION)
    md.traits = 0
    return None


def _handler(fn: Callable[[list[np.ndarray], list[np.ndarray]], None]) -> Any:
    """The C handler around `fn(args, rets)`, which reads the argument buffers and writes the
    result buffers (NumPy views); any exception it raises becomes the call's error."""

    def handler(pointer) -> int | None:
        frame = pointer.contents
        try:
            if frame.extension_start and frame.extension_start.contents.type == (
                _EXTENSION_METADATA
            ):
                return _metadata(frame)
            if frame.stage != _STAGE_EXECUTE:
                return _error(frame, f"FFI handler called at stage {frame.stage}, not EXECUTE")
            args = [_array(frame.args.items[i]) for i in range(frame.args.size)]
            rets = [_array(frame.rets.items[i]) for i in range(frame.rets.size)]
            fn(args, rets)
            return None
        except BaseException as err:  # noqa: BLE001 -- nothing may unwind into XLA
            try:
                return _error(frame, f"{type(err).__name__}: {err}")
            except BaseException:  # noqa: BLE001
                return None

    return _Handler(handler)


#: The handlers registered in this process, by target name: XLA keeps only their addresses, so
#: the ctypes objects must live as long as the process (each name is registered once).
_REGISTERED: dict[str, object] = {}
_LOCK = threading.Lock()


def register_cpu_target(
    name: str, fn: Callable[[list[np.ndarray], list[np.ndarray]], None]
) -> None:
    """Registers `fn(args, rets)` as the CPU FFI target `name` (once per process; a second
    registration of the name does nothing). Call it as `jax.ffi.ffi_call(name, ...)`."""
    with _LOCK:
        if name in _REGISTERED:
            return
        handler = _handler(fn)
        address = ctypes.cast(handler, ctypes.c_void_p).value
        jax.ffi.register_ffi_target(name, jax.ffi.pycapsule(address), platform="cpu")
        _REGISTERED[name] = handler


def registered_targets() -> tuple[str, ...]:
    """The names of the FFI targets registered in this process (`register_cpu_target`)."""
    with _LOCK:
        return tuple(sorted(_REGISTERED))
