"""Without numba (``STT_OFFBOARD_NO_NUMBA=1``) the funnel and the guard run their kernels' source
as plain Python (``_jit.kernel`` returns the function) and give the compiled numbers.

One subprocess (numba is decided at import) replays the same seeded open-loop inputs as this
process: 4 × 150 ticks of funnel + guard (2D/3D, order 1/2; x inside, on and outside the tube,
obstacles and workspace faces near enough for the guard to act). How close, and why:

* funnel: bit for bit (``repr`` of every float). Its norm is the kernel's own port of
  CPython's ``math.hypot`` (``_hypot3``), the rest is IEEE arithmetic in the same order and
  libm's ``log``/``exp``, which numba calls too.
* guard: the same active counts, values within 1e-12 relative: its saturation uses
  ``math.hypot``, which is libm's ``hypot`` compiled and CPython's own algorithm uncompiled;
  the two differ in the last bit now and then (seen: 1.3e-15 relative, 1 tick in 800).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from stt_offboard.core._jit import HAVE_NUMBA
from stt_offboard.core.funnel import FunnelController
from stt_offboard.core.guard import CollisionGuard
from stt_offboard.core.types import (
    FunnelParams,
    GuardParams,
    ObstacleSet,
    TubeCertificate,
    TubeSample,
    VehicleLimits,
    Workspace,
)

QUAD = VehicleLimits(accel_max_xy_mps2=5.0, accel_max_up_mps2=4.0, accel_max_down_mps2=3.0,
                     speed_max_xy_mps=2.5, speed_max_z_mps=2.0)
CERT = TubeCertificate(True, True, True, 1.0, 1.0, 1, False, False)


def run() -> dict[str, Any]:
    """Funnel and guard outputs of the seeded replay, floats as ``repr`` strings."""
    rng = np.random.default_rng(2026)
    rows: list[list[Any]] = []
    for dim in (2, 3):
        for order in (1, 2):
            funnel = FunnelController(
                FunnelParams(order=order, feedforward_smoothing=0.7), QUAD, dim)
            guard = CollisionGuard(GuardParams(trigger_fraction=0.3), QUAD, dim, order,
                                   vehicle_radius_m=0.1,
                                   workspace=Workspace((0.0,) * dim, (9.0,) * dim))
            for k in range(150):
                t = 0.02 * k
                c = rng.uniform(1.0, 8.0, dim)
                x = c + rng.normal(0.0, 1.0, dim) * rng.choice([0.1, 0.5, 0.9, 1.5])
                v, cv = rng.uniform(-2.5, 2.5, dim), rng.uniform(-1.5, 1.5, dim)
                f = funnel.update(t, x, v, TubeSample(t, c, cv, 0.9, 0.0, "reach", 0, CERT))
                m = int(rng.integers(0, 8))
                obs = ObstacleSet(t, np.arange(m, dtype=np.int64),
                                  x + rng.uniform(-2.0, 2.0, (m, dim)),
                                  rng.uniform(-1.0, 1.0, (m, dim)), rng.uniform(0.3, 1.0, m),
                                  rng.uniform(-0.1, 0.1, m))
                g = guard.filter(f.command, x, v, obs)
                rows.append([
                    [repr(a) for a in f.command.tolist()], repr(f.e1), repr(f.e2_max),
                    [f.outside_tube, f.velocity_funnel_violated, f.reference_saturated,
                     f.command_saturated], repr(funnel.last_gamma_mps),
                    g.command.tolist(), g.active_constraints, g.min_gap_m, g.max_required_mps2])
    return {"have_numba": HAVE_NUMBA, "kernels": [funnel.kernel, guard.kernel], "rows": rows}


def test_plain_python_kernels_give_the_compiled_numbers() -> None:
    env = dict(os.environ, STT_OFFBOARD_NO_NUMBA="1")
    proc = subprocess.run([sys.executable, str(Path(__file__))], capture_output=True, text=True,
                          env=env, timeout=300, cwd=Path(__file__).resolve().parents[2])
    assert proc.returncode == 0, proc.stderr[-3000:]
    plain = json.loads(proc.stdout)
    assert plain["have_numba"] is False and plain["kernels"] == ["python", "python"]
    here = json.loads(json.dumps(run()))  # the same JSON round trip as the child's
    assert here["kernels"] == (["numba"] * 2 if HAVE_NUMBA else ["python"] * 2)
    assert len(plain["rows"]) == len(here["rows"]) == 600
    acted = 0
    for p, h in zip(plain["rows"], here["rows"], strict=True):
        assert p[:5] == h[:5]  # the funnel: bit for bit
        assert p[6] == h[6]  # active constraints
        acted += h[6] > 0
        for a, b in zip(p[5] + p[7:], h[5] + h[7:], strict=True):
            assert a == b or math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12), (p, h)
    assert acted > 60  # the guard acted, not only passed through


if __name__ == "__main__":
    print(json.dumps(run()))
