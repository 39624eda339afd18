"""Run a tube test module on both implementations of SpatiotemporalTube.

``from _tube_kernels import tube_kernel  # noqa: F401`` in a test module makes every test in it
run once per kernel ("numpy", the reference, and "numba", the compiled translation, when
numba imports): the fixture sets the constructor's default ``kernel`` for the module, so
every ``SpatiotemporalTube(task, params)`` in the tests (and in code they call, e.g.
check_mission_assumptions) builds that kernel's tube.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from stt_offboard.core._jit import HAVE_NUMBA
from stt_offboard.core.tube import SpatiotemporalTube

KERNELS = ["numpy", "numba"] if HAVE_NUMBA else ["numpy"]


@pytest.fixture(scope="module", params=KERNELS, autouse=True)
def tube_kernel(request: pytest.FixtureRequest) -> Iterator[str]:
    kernel = str(request.param)
    init = SpatiotemporalTube.__init__
    saved = init.__defaults__
    init.__defaults__ = (kernel,)
    try:
        assert SpatiotemporalTube._default_kernel() == kernel  # the switch took
        yield kernel
    finally:
        init.__defaults__ = saved
