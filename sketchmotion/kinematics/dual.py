"""Constants that keep elementwise arithmetic native under forward-mode AD.

The solver's Jacobian runs :func:`sketchmotion.problem.torch_eval.evaluate` under ``torch.func.jvp`` (vmapped over
the colours). In torch 2.13 an elementwise op between a dual tensor and a plain tensor or
number gives the plain operand a ZeroTensor tangent whose handling goes through Python meta
functions: about 0.3 ms per op instead of 10 us, over a hundred times per Jacobian. A constant
made a dual with a zero tangent at the same level (by concatenating it with an empty slice of
a dual) takes the native path. Outside AD it is a cheap copy.
"""
from __future__ import annotations

import numpy as np
import torch


try:
    _wrapped = torch._C._functorch.is_functorch_wrapped_tensor
except AttributeError:                                     # pragma: no cover - other torch builds
    _wrapped = None


def is_transformed(x: torch.Tensor) -> bool:
    """Whether x lives inside a torch.func transform (jvp, vmap, grad)."""
    return _wrapped is None or bool(_wrapped(x))


def constant(c, like: torch.Tensor) -> torch.Tensor:
    """c (array, tensor or number) as a tensor of ``like``'s dtype at ``like``'s AD level (a plain
    tensor when ``like`` is not inside a torch.func transform: the cheap path of plain evaluations)."""
    c = torch.as_tensor(np.asarray(c) if not isinstance(c, torch.Tensor) else c, dtype=like.dtype)
    if not is_transformed(like):
        return c
    return torch.cat([like.reshape(-1)[:0] if like.ndim <= 1 else like[(0,) * (like.ndim - 1)][:0],
                      c.reshape(-1)]).reshape(c.shape)
