"""Golden tick-by-tick regressions (issue 20): today's tube, look-ahead and flight stack against
recordings from the tree where the numpy twin and the numba kernel were proven equal.

What the twin comparison covered and the oracle (_tube_reference.py) does not: the stiffness
cap (T15), the workspace walls (T13), the look-ahead's side choice (T14) and detours (T16), and
the closed loop of the paper's case studies (funnel command included). tools/record_golden.py
flies the scenes (its SCENES; how to re-record after an intended change is in its docstring);
here the same builders fly with today's code and every recorded field must agree BIT FOR BIT
(compared as uint64 bit patterns, so -0.0 ≠ 0.0 and NaN = NaN): the recording ran the numba
kernel of e014144, today's is that kernel (the one implementation since issue 20), compiled
from the same source with the same flags (no fastmath), and the scenes are deterministic
(seeded noise, disturbance and random walks; virtual time). No tolerance anywhere: a
difference is a behaviour change the lead must see, not noise.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest

from tools import record_golden as rg

GOLDEN = Path(__file__).resolve().parent / "golden"
NAMES = sorted(rg.SCENES)


@functools.cache
def _today(name: str) -> dict[str, np.ndarray]:
    return rg.SCENES[name].fly()


def _recorded(name: str, directory: Path = GOLDEN) -> dict[str, np.ndarray]:
    with np.load(directory / f"{name}.npz", allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _meta(name: str) -> dict:
    return json.loads((GOLDEN / f"{name}.json").read_text())


def differences(scene: str, recorded: Mapping[str, np.ndarray],
                today: Mapping[str, np.ndarray], limit: int = 8) -> list[str]:
    """One line per field that is not bit for bit the recording: the first differing tick
    (row index and t_s), both values, how many ticks differ and the largest |difference|."""
    out = [f"{scene}: field {k!r} recorded but not produced today"
           for k in sorted(set(recorded) - set(today))]
    out += [f"{scene}: field {k!r} produced today but not recorded"
            for k in sorted(set(today) - set(recorded))]
    t_s = recorded.get("t_s", np.zeros(0))
    for k in sorted(set(recorded) & set(today)):
        a = np.ascontiguousarray(recorded[k], dtype=np.float64)
        b = np.ascontiguousarray(today[k], dtype=np.float64)
        if a.shape != b.shape:
            out.append(f"{scene}: {k}: shape {a.shape} recorded, {b.shape} today")
            continue
        bad = a.view(np.uint64) != b.view(np.uint64)
        rows = np.flatnonzero(bad.reshape(a.shape[0], -1).any(axis=1)) if a.size else []
        if len(rows) == 0:
            continue
        i = int(rows[0])
        t = f", t = {t_s[i]:.2f} s" if i < t_s.shape[0] else ""
        with np.errstate(invalid="ignore"):
            diff = np.abs(a - b)[bad]
        finite = diff[np.isfinite(diff)]
        worst = f"{finite.max():.3e}" if finite.size else "non-finite"
        out.append(f"{scene}: {k}: first at tick row {i}{t}: recorded {a[i].tolist()}, today "
                   f"{b[i].tolist()}; {len(rows)} of {a.shape[0]} ticks differ, max |diff| "
                   f"{worst}")
    return out[:limit] + ([f"... {len(out) - limit} more"] if len(out) > limit else [])


def test_every_scene_is_recorded_and_nothing_else() -> None:
    files = {p.stem for p in GOLDEN.glob("*.npz")}
    assert files == set(NAMES)
    assert {p.stem for p in GOLDEN.glob("*.json")} == set(NAMES)
    total = sum(p.stat().st_size for p in GOLDEN.iterdir())
    assert total < 1_000_000, total


@pytest.mark.parametrize("name", NAMES)
def test_scene_parameters_are_the_recorded_ones(name: str) -> None:
    """A preset changed since the recording (profiles.py, scenarios.py) shows up here first,
    by name, before its ticks do."""
    meta = _meta(name)
    assert meta["kernel"] == "numba" and meta["scene"] == name
    assert meta["parameters"] == rg.SCENES[name].describe()
    assert meta["ticks"] == rg.SCENES[name].ticks


@pytest.mark.parametrize("name", NAMES)
def test_scene_is_the_recording_bit_for_bit(name: str) -> None:
    diffs = differences(name, _recorded(name), _today(name))
    assert not diffs, "behaviour changed since " + _meta(name)["commit"][:7] + ":\n" + \
        "\n".join(diffs)


def test_the_recordings_exercise_what_they_are_for() -> None:
    """So that a re-recording cannot quietly lose its point: the cap sub-steps, the walls
    bind, the selector switches sides, a detour is taken, the closed loops avoid and command."""
    ch = _recorded("stiffness_channel")
    assert ch["cert_substeps"].max() > 1 and np.all(ch["cert_tube_clear"] == 1.0)
    wall = _recorded("workspace_wall")
    assert wall["cert_workspace_clearance_m"].min() < 0.05
    assert np.all(wall["cert_in_workspace"] == 1.0)
    for name in ("lookahead_sides", "lookahead_sides_3d"):
        rec = _recorded(name)
        assert len(set(rec["side_label"].tolist())) >= 3
        assert np.isfinite(rec["lookahead_scores"]).any(axis=1).sum() > 20
    det = _recorded("detour_crowd")
    assert det["detour_active"].sum() > 0
    assert np.any(det["goal_m"] != det["goal_m"][0], axis=1).any()
    for name in ("paper_3d_closed_loop", "paper_2d_closed_loop", "paper_2d_quad_closed_loop"):
        rec = _recorded(name)
        assert rec["active_obstacles"].max() >= 1 and np.all(rec["cert_tube_clear"] == 1.0)
        assert np.abs(rec["command"]).max() > 0.1
        # the runner's command is the stack's (after the guard), tick for tick
        assert np.array_equal(rec["command"], rec["sim_command"])


@pytest.mark.parametrize(("field", "row", "how"), [
    ("radius_m", 137, "ulp"),  # one ulp of ρ
    ("cert_centre_margin_ok", 42, "flip"),  # a certificate verdict
    ("tube_exit_m", 200, "negzero"),  # 0.0 -> -0.0 (bitwise, not ==)
    ("guard_min_gap_m", 10, "ulp"),
])
def test_a_perturbed_recording_is_reported(tmp_path: Path, field: str, row: int,
                                           how: str) -> None:
    """The comparison can fail: one value changed in a temp copy of a recording is reported
    with its scene, field and tick, and nothing else is."""
    name = "paper_2d_closed_loop"
    rec = _recorded(name)
    a = rec[field].copy()
    if how == "ulp":
        a[row] = np.nextafter(a[row], math.inf)
    elif how == "flip":
        a[row] = 1.0 - a[row]
    else:
        assert a[row] == 0.0 and not np.signbit(a[row])
        a[row] = -0.0
    np.savez_compressed(tmp_path / f"{name}.npz", **{**rec, field: a})
    diffs = differences(name, _recorded(name, tmp_path), _today(name))
    assert len(diffs) == 1, diffs
    assert diffs[0].startswith(f"{name}: {field}: first at tick row {row}, ")
    assert "1 of 300 ticks differ" in diffs[0]


def test_a_missing_or_reshaped_field_is_reported() -> None:
    today = _today("workspace_wall")
    rec = dict(_recorded("workspace_wall"))
    del rec["radius_rate_mps"]
    rec["centre_m"] = rec["centre_m"][:-1]
    diffs = differences("workspace_wall", rec, today)
    assert diffs == ["workspace_wall: field 'radius_rate_mps' produced today but not recorded",
                     "workspace_wall: centre_m: shape (299, 2) recorded, (300, 2) today"]
