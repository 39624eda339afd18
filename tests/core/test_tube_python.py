"""The tube has one implementation, tube_kernel.py: compiled by numba, or (numba not
importable, or ``STT_OFFBOARD_NO_NUMBA`` set, as in the ``stt-offboard check`` process) the
same functions run as plain Python. Here both fly the same short scenes, the uncompiled one
in a subprocess, and must give the same numbers BIT FOR BIT: numba compiles without fastmath
(IEEE semantics, no reassociation, no contraction into FMA) and the kernels' loops fix the
order of every sum, so Python floats and the compiled code do the same operations on the
same doubles. (math.sqrt/exp/log are correctly rounded or libm in both.)

Scenes: 2D with 100 obstacles, the look-ahead with detour candidates (T14, T16) and the
workspace faces (T13); 3D with 150 obstacles, the flight preset (acceleration limit,
relative side choice T12, stiffness cap T15) and the look-ahead; and 20 single ticks from
test_tube_kernel.py's random states near the margins (sub-steps, halving, last resort,
overrides, the stay phase), the stiffness cap on. Everything the tube returns each tick is
compared: centre, σ̇, ρ, ρ̇, the certificate, the goal in force, the side label, and the
state after a single tick.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from stt_offboard.core._jit import HAVE_NUMBA
from stt_offboard.core.lookahead import LookaheadParams, SideSelector
from stt_offboard.core.profiles import VEHICLE_TUBE
from stt_offboard.core.tube import SpatiotemporalTube
from stt_offboard.sim.scenarios import LOOKAHEAD_DEFAULTS, random_scenario

DT_S = 0.02


def _hex(x: Any) -> Any:
    if isinstance(x, float):
        return x.hex()
    if isinstance(x, (list, tuple)):
        return [_hex(v) for v in x]
    return x


TICKS = (25, 60)  # of the 2D and the 3D flight (the 2D look-ahead is the costly one)
SINGLE_TICKS = 20


def fly() -> dict[str, Any]:
    """Both scenes, every tick's outputs as exact hex strings (and how the kernels ran)."""
    from test_tube_kernel import PARAMS, _random_case

    scenes = [
        (random_scenario(300008, 2, 100, vehicle="first_order"), None, LOOKAHEAD_DEFAULTS),
        (random_scenario(18, 3, 150), VEHICLE_TUBE, LookaheadParams()),
    ]
    out: dict[str, Any] = {"rows": [], "kernel": ""}
    for (sc, params, look), ticks in zip(scenes, TICKS, strict=True):
        tube = SpatiotemporalTube(sc.task, sc.tube_params if params is None else params)
        sel = SideSelector(look)
        out["kernel"] = tube.kernel
        for k in range(1, ticks + 1):
            ob = sc.obstacles.at(k * DT_S)
            sel.before_step(tube, ob)
            s = tube.step(k * DT_S, ob)
            c = s.certificate
            out["rows"].append(_hex([
                s.centre_m.tolist(), s.centre_velocity_mps.tolist(), s.radius_m,
                s.radius_rate_mps, s.active_obstacles, repr(c), tube.goal_m.tolist(),
                sel.label, c.substeps]))
        out.setdefault("decisions", []).append(sel.decisions)
    names = sorted(PARAMS)
    for seed in range(SINGLE_TICKS):
        task, params, state, t_s, obs = _random_case(seed, 2 + seed % 2, (seed * 7) % 61,
                                                     names[seed % len(names)])
        tube = SpatiotemporalTube(task, replace(params, stiffness_step_factor=1.0))
        tube._import_state(state)
        s = tube.step(t_s, obs)
        after = tube._export_state()
        out["rows"].append(_hex([
            s.centre_m.tolist(), s.centre_velocity_mps.tolist(), s.radius_m,
            s.radius_rate_mps, s.active_obstacles, repr(s.certificate),
            after["cvel"].tolist(), after["mem_ids"].tolist(), after["mem_v"].tolist(),
            after["near"], s.certificate.substeps, s.certificate.fallback_step]))
    return out


def test_plain_python_kernels_give_the_compiled_numbers_bit_for_bit() -> None:
    env = dict(os.environ, STT_OFFBOARD_NO_NUMBA="1")
    code = ("import json, sys; sys.path.insert(0, sys.argv[1]); import test_tube_python as t; "
            "print(json.dumps(t.fly()))")
    res = subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent)],
                         capture_output=True, text=True, timeout=600, env=env)
    assert res.returncode == 0, res.stderr
    plain = json.loads(res.stdout.splitlines()[-1])
    here = fly()
    assert plain["kernel"] == "python"
    assert here["kernel"] == ("numba" if HAVE_NUMBA else "python")
    assert len(plain["rows"]) == len(here["rows"]) == sum(TICKS) + SINGLE_TICKS
    for k, (a, b) in enumerate(zip(here["rows"], plain["rows"], strict=True)):
        assert a == b, (k, a, b)
    assert plain["decisions"] == here["decisions"] and min(here["decisions"]) > 0
    # the scenes reach what they are for: active avoidance in both flights, sub-steps and
    # the last resort among the single ticks
    n2, n3 = TICKS
    flown2, flown3, single = (here["rows"][:n2], here["rows"][n2:n2 + n3],
                              here["rows"][n2 + n3:])
    assert sum(r[4] > 0 for r in flown2) > 20 and sum(r[4] > 0 for r in flown3) > 30
    assert sum(r[10] > 1 for r in single) > 5 and sum(r[11] for r in single) >= 3
