"""Test/tool helper: a module's numba kernels as the plain Python they are without numba.

``uncompiled(funnel_kernel).funnel_update`` runs the kernel's source uncompiled, in-process,
with its helpers uncompiled too (each dispatcher's ``py_func`` re-bound to globals where the
other kernels are plain functions as well): what ``STT_OFFBOARD_NO_NUMBA=1`` runs, without a
second process. Without numba the module's functions are returned as they are.
"""

from __future__ import annotations

import types
from typing import Any


def uncompiled(module: types.ModuleType) -> Any:
    """A namespace with ``module``'s globals, every numba dispatcher replaced by its Python
    function (which then calls the other replaced functions, not the compiled ones)."""
    g = dict(vars(module))
    for name, obj in vars(module).items():
        py = getattr(obj, "py_func", None)
        if isinstance(py, types.FunctionType):
            g[name] = types.FunctionType(py.__code__, g, name, py.__defaults__, py.__closure__)
    return types.SimpleNamespace(**g)
