"""The `jaxinterp` command line: `interpolate`, `animate`, `demo` and `report` (private; the
entry point is `main`)."""

from ._main import main as main
