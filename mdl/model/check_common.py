"""Small helpers shared by the parts of the checker."""

from __future__ import annotations

import numpy as np

from ..base.errors import CheckError
from .ir import Apply, Const, Type


def err(message: str, node) -> CheckError:
    return CheckError(message, node.span)


def fit_shape(ir, shape: tuple[int, ...]):
    """A scalar given for a vector variable, as that vector (``u = 0`` for ``input u[2]``).

    The model promises one expression per variable with the variable's shape; a bare scalar
    used to stay (), so its compiled law returned (B,) where (B, n) was due.
    """
    if ir.type.shape == shape:
        return ir
    if isinstance(ir, Const):
        return Const(np.broadcast_to(ir.value, shape).astype(float), Type("num", shape))
    return Apply("stack", (ir,) * shape[0], Type("num", shape))


def article(noun: str) -> str:
    return f"an {noun}" if noun[:1] in "aeiou" else f"a {noun}"


def family_key(name: str, indices: tuple[int, ...]) -> str:
    return f"{name}[{', '.join(map(str, indices))}]" if indices else name
