"""Solver options refused when the solver is built: `CG`, `Cholesky` (`jaxinterp.solve`) and
`LocalGlobal` (`jaxinterp.realize`), each naming the option, its allowed values and the value given.
"""

import pytest

import jaxinterp as ji


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: ji.CG(rtol=-1.0), "CG rtol must be a finite number >= 0, got -1.0"),
        (lambda: ji.CG(max_steps=0), "CG max_steps must be an integer >= 1, got 0"),
        (
            lambda: ji.Cholesky(backend="lapack"),
            "backend must be 'auto', 'qdldl', 'cholespy', 'scipy' or 'cholmod', got 'lapack'",
        ),
        (lambda: ji.LocalGlobal(mode="asap"), "mode must be 'arap' or 'aeap', got 'asap'"),
    ],
    ids=["cg-rtol", "cg-max-steps", "cholesky-backend", "local-global-mode"],
)
def test_bad_solver_options_are_refused(make, match):
    with pytest.raises(ValueError, match=match):
        make()
