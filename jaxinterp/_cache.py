r"""JAX's persistent compilation cache, in a folder of jaxinterp's own.

XLA compilation dominates a process's first frame. JAX can keep compiled programs on disk and load
them in a later process instead of compiling again; `use_compilation_cache()` switches that on in
a folder under the user's cache directory. The command line calls it at start-up; a library user
calls it once, before the first frame:

    import jaxinterp as ji
    ji.use_compilation_cache()            # ~/.cache/jaxinterp/xla, or $JAXINTERP_CACHE_DIR
    ji.use_compilation_cache("/scratch/xla")   # a folder of your choice

`JAXINTERP_CACHE_DIR` moves the folder, or turns the cache off with `off`; remove the folder to
clear it. JAX does not store programs that contain host callbacks (`jax.pure_callback`,
`jax.debug.callback`, `equinox.error_if`). The frame programs that `jaxinterp.Programs` compiles
for a concrete call hold none: the host factorization is an XLA FFI custom call found by name
(`jaxinterp.solve._host_solve`), and the run-time checks are a status the program returns
(`jaxinterp.solve._checks`). Two kinds are still compiled in every process: a batch whose
checks sit in a `vmap`-ed `lax.while_loop` (CETM's Newton iteration, `CG` solves), which keeps
`equinox.error_if`, and anything traced under the user's own `jax.jit`.

Beside JAX's files, the folder `jaxinterp-programs` keeps the frame programs as traced and
lowered (`jaxinterp._program_store`), so that a later process skips tracing them too; removing
the folder clears both.
"""

from __future__ import annotations

import os
import pathlib

#: The environment variable that moves the cache folder, or turns the cache off (`off`).
CACHE_ENV = "JAXINTERP_CACHE_DIR"


def default_cache_dir() -> pathlib.Path | None:
    """The folder `use_compilation_cache()` uses: `$JAXINTERP_CACHE_DIR`, else
    `$XDG_CACHE_HOME/jaxinterp/xla` (`~/.cache/jaxinterp/xla`); `None` when the variable says
    `off` (or `0`, `false`, `no`, `none`, empty)."""
    value = os.environ.get(CACHE_ENV)
    if value is not None:
        if value.strip().lower() in ("", "off", "0", "false", "no", "none"):
            return None
        return pathlib.Path(value).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache"
    return pathlib.Path(base) / "jaxinterp" / "xla"


def use_compilation_cache(path: str | os.PathLike | None = None) -> pathlib.Path | None:
    r"""Switch on JAX's persistent compilation cache in `path` (default `default_cache_dir()`).

    Every program compiled from then on, in this process and in later ones that call this too,
    is stored there, and loaded instead of compiled when it is met again (same program, JAX
    version and machine). It sets JAX's global options `jax_compilation_cache_dir`,
    `jax_persistent_cache_min_compile_time_secs` and `..._min_entry_size_bytes` to 0 (every
    program is kept): the cache belongs to the process, as JAX's own does.

    **Returns:** the folder, created if needed; `None` (and nothing changed) when no `path` is
    given and `JAXINTERP_CACHE_DIR=off`, or the default folder cannot be created (a read-only
    home: then programs are compiled as without the cache).

    **Raises:** `OSError` when a given `path` cannot be created.
    """
    import jax

    folder = pathlib.Path(path).expanduser() if path is not None else default_cache_dir()
    if folder is None:
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        if path is not None:
            raise
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
