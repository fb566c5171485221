"""Run-time errors that name the first failing face and how many faces fail.

`equinox.branched_error_if` picks its message from a sequence by a traced index; here the index
encodes `(first, count)`, and the sequence builds each message lazily from a template, so no
tuple of `n_faces * CAP` messages is ever made.
"""

from collections.abc import Sequence
from typing import TypeVar

import jax.numpy as jnp
from jaxtyping import Array, Bool, PyTree

from ..solve._checks import branched_error_if

_X = TypeVar("_X", bound=PyTree)


class _FaceMessages(Sequence):
    """Message `first * CAP + min(count, CAP - 1)`: `template` with `{many}` (the count, or
    "at least ..." at the cap) and `{first}` filled in."""

    CAP = 1024

    def __init__(self, template: str, n_faces: int):
        self.template, self.n_faces = template, int(n_faces)

    def __len__(self) -> int:
        return self.n_faces * self.CAP

    def __getitem__(self, index):
        first, count = divmod(int(index), self.CAP)
        many = f"{count}" if count < self.CAP - 1 else f"at least {count}"
        return self.template.format(many=many, first=first, n_faces=self.n_faces)

    def __hash__(self):
        return hash((type(self), self.template, self.n_faces))

    def __eq__(self, other):
        return type(other) is type(self) and (other.template, other.n_faces) == (
            self.template,
            self.n_faces,
        )


def error_if_faces(x: _X, bad: Bool[Array, " F"], template: str) -> _X:
    """`x` with a run-time error when any face is `bad`; the message is `template` with
    `{many}` (how many faces), `{first}` (the first one) and `{n_faces}` filled in."""
    count = jnp.sum(bad)
    cap = _FaceMessages.CAP
    index = jnp.argmax(bad) * cap + jnp.minimum(count, cap - 1)
    return branched_error_if(x, count > 0, index, _FaceMessages(template, bad.shape[0]))
