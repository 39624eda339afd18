"""One place that decides how the core's compiled kernels are built.

Each hot path (tube, funnel, guard, wall images) has one implementation, written as a numba
kernel. With numba it is compiled; without numba, or with STT_OFFBOARD_NO_NUMBA=1, ``kernel``
returns the plain function, so the same source runs as Python (``HAVE_NUMBA`` says which).
The tests check the kernels against independent numpy oracles in tests/core/.

Kernels are compiled with IEEE semantics (no fastmath: NaN/inf checks must hold) and numpy's
error model (1/0 → inf, as the oracles), and cached on disk so a companion computer compiles
once, not at every start. Compilation happens on first call; the runtime warms the kernels up
before arming (``warm_up`` in the owning module).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from types import ModuleType
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

F = TypeVar("F", bound=Callable[..., Any])

_numba: ModuleType | None
try:  # pragma: no cover - exercised by whichever environment runs the tests
    if os.environ.get("STT_OFFBOARD_NO_NUMBA"):
        raise ImportError("disabled by STT_OFFBOARD_NO_NUMBA")
    # numba.np.arraymath probes scipy.linalg.cython_blas when it is imported (numba imports it
    # at the first compile or cache load; the probe is for np.dot on arrays); importing
    # scipy.linalg costs every process 0.4-0.8 s and ~20 MB of RSS (the `fly` start-up and
    # RSS targets, docs/benchmark.md). No kernel of this project uses BLAS (np.dot / @ on
    # arrays), so arraymath is imported here with the probe made to fail, and scipy.linalg is
    # importable again right after. STT_OFFBOARD_NUMBA_BLAS=1 keeps numba's BLAS support.
    _BLAS = "scipy.linalg.cython_blas"
    _hide_blas = not os.environ.get("STT_OFFBOARD_NUMBA_BLAS") and _BLAS not in sys.modules \
        and "numba" not in sys.modules
    if _hide_blas:
        sys.modules[_BLAS] = None  # type: ignore[assignment]  # import → ImportError
    try:
        import numba as _numba
        import numba.np.arraymath  # noqa: F401  (see above)
    finally:
        if _hide_blas and sys.modules.get(_BLAS, 0) is None:
            del sys.modules[_BLAS]

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    _numba = None
    HAVE_NUMBA = False


def kernel(func: F) -> F:
    """``numba.njit`` with the project's settings, or the plain function without numba."""
    if _numba is None:
        return func
    jitted = _numba.njit(cache=True, fastmath=False, error_model="numpy", nogil=True)(func)
    return cast(F, jitted)


def widest_array(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """A read-only, strided float64 copy of ``a``: the widest array type numba dispatches to.
    A warm-up that compiles one specialisation on these and then locks the dispatcher
    (``disable_compile``) gets one that writable, read-only, contiguous and strided arrays
    all fit, so no control tick compiles."""
    wide = np.zeros((*a.shape[:-1], 2 * a.shape[-1]))[..., ::2]
    wide[...] = a
    wide.flags.writeable = False
    return wide


def release_link_ir(dispatcher: Any) -> int:
    """Free the LLVM IR numba keeps beside each compiled specialisation of an entry kernel;
    returns how many modules were freed (0 without numba, or where numba lacks them).

    numba keeps every kernel's IR (``CodeLibrary._shared_module``; for a kernel loaded from the
    disk cache, its whole bitcode parsed back into an LLVM module) so that a jitted caller
    compiled later can link and inline it. The machine code that runs is separate and stays.
    For the tube's entry points the IR is ~8-16 MB each, ~10 % of the ``fly`` process's memory
    (the RSS target, docs/benchmark.md). Only an entry kernel may give it up: one that no
    other kernel calls (``ENTRY_KERNELS``, checked in tests/core/test_jit_release.py), locked with
    ``disable_compile`` first so that it never compiles again. Call right after each entry's
    load: the next load then reuses the memory, which lowers the peak, not only the total."""
    if _numba is None:
        return 0
    if getattr(dispatcher, "_can_compile", False):
        raise ValueError(f"release_link_ir: {dispatcher} is not locked (disable_compile)")
    freed = 0
    for cres in getattr(dispatcher, "overloads", {}).values():
        library = getattr(cres, "library", None)
        if getattr(library, "_shared_module", None) is not None:
            library._shared_module = None  # type: ignore[union-attr]
            freed += 1
    return freed


# The kernels the Python side calls and no kernel calls (see release_link_ir), by module.
ENTRY_KERNELS: dict[str, tuple[str, ...]] = {
    "stt_offboard.core.tube_kernel": ("tube_sample", "tube_rollouts"),  # not tube_step
    "stt_offboard.core.funnel_kernel": ("funnel_update",),
    "stt_offboard.core.guard": ("_guard_kernel",),
    "stt_offboard.core.flight_stack": ("_nearest_kernel",),
    "stt_offboard.link.codec": ("_batch_kernel",),  # the receive path's batch classifier
}
