"""The public surface: every name of `jaxinterp/__init__.pyi` resolves, and importing the package
(or the command line's help and argument errors) does not import JAX."""

import subprocess
import sys

import jaxinterp as ji


def test_every_public_name_resolves():
    assert len(ji.__all__) >= 50
    for name in ji.__all__:
        value = getattr(ji, name)
        assert value is not None, name
        assert name in dir(ji)
    assert ji.Interpolator.__module__ == "jaxinterp._interpolate"
    assert ji.deform.__name__ == "jaxinterp.deform"


def test_unknown_name_is_an_attribute_error():
    import pytest

    with pytest.raises(AttributeError, match="no attribute 'Interpolater'"):
        ji.Interpolater  # noqa: B018


def test_import_help_and_usage_errors_do_not_import_jax():
    code = (
        "import sys, jaxinterp\n"
        "from jaxinterp._cli._main import main\n"
        "assert 'jax' not in sys.modules, 'import jaxinterp imported JAX'\n"
        "for argv in (['--help'], ['interpolate', '--help'], ['interpolate', 'a.obj']):\n"
        "    try:\n"
        "        main(argv)\n"
        "    except SystemExit as exit:\n"
        "        assert exit.code in (0, 2), exit.code\n"
        "assert 'jax' not in sys.modules, 'the CLI imported JAX for --help or a usage error'\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "usage: jaxinterp" in proc.stdout
