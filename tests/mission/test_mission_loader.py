"""Mission files: every example loads; every malformed file fails located (FILE:LINE: path)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stt_offboard.fake_px4.obstacles import ObstacleScript
from stt_offboard.mission.loader import (
    MAX_FILE_BYTES,
    LoadedMission,
    MissionError,
    load_mission,
    load_mission_text,
)
from stt_offboard.sim.obstacles import RandomWalk
from stt_offboard.sim.scenarios import paper_case_2d, paper_case_3d

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
EXAMPLES = sorted(MISSIONS.glob("*.yaml"))
M3 = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

BASE = """\
name: t
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
"""
BASE_2D = """\
name: t2
altitude_m: 2.5
legs:
  - start: {centre_m: [1, 1], radius_m: 1}
    target: {centre_m: [8, 8], radius_m: 1}
    t_c_s: 18
"""
OBST = "obstacles:\n  virtual:\n    - "
BOMB = ("a: &a [x, x, x, x, x, x, x, x, x, x]\n"
        + "".join(f"{n}: &{n} [{', '.join([f'*{p}'] * 10)}]\n"
                  for p, n in zip("abcde", "bcdef", strict=True)))


def test_examples_exist() -> None:
    names = {p.name for p in EXAMPLES}
    assert {"paper_3d.yaml", "paper_2d.yaml", "dense_60.yaml", "multi_leg.yaml",
            "first_flight.yaml"} <= names


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_example_loads(path: Path) -> None:
    m = load_mission(path)
    assert isinstance(m, LoadedMission) and m.source == str(path)
    assert m.legs_ned and m.dim in (2, 3)
    assert path.read_text().startswith("# yaml-language-server: $schema=./mission.schema.json")
    for leg in m.legs_ned:
        assert leg.task.dim == m.dim and leg.task.workspace == m.geofence_ned
    if m.dim == 3:  # flown above home: NED down is negative for every start and target
        assert all(leg.task.start_m[2] < 0 and leg.task.target_m[2] < 0 for leg in m.legs_ned)


def test_paper_3d_is_the_simulators_case_in_ned() -> None:
    m = load_mission(MISSIONS / "paper_3d.yaml")
    sc = paper_case_3d()
    (leg,) = m.legs_ned
    assert leg.task.start_m == (1.0, 1.0, -1.0) and leg.task.target_m == (8.0, 8.0, -8.0)
    assert leg.task.t_c_s == sc.task.t_c_s == 16.0
    assert m.geofence_ned is not None
    assert m.geofence_ned.lo_m == (-1.5, -1.5, -10.5) and m.geofence_ned.hi_m == (10.5, 10.5, 0.0)
    assert m.profile.tube.k1 * leg.task.t_c_s > 1
    assert m.takeoff_altitude_m == 1.5 and leg.needs_transit
    # every deterministic obstacle is the simulator's, mapped ENU → NED (the random walk's
    # realisation is drawn in NED: its law, not its track, is the same)
    ours, theirs = m.virtual_obstacles, sc.obstacles
    assert list(ours.at(0.0).ids) == [1, 2, 3, 4, 5]
    det = [j for j, s in enumerate(theirs.specs) if not isinstance(s.motion, RandomWalk)]
    assert len(det) == 4
    for t in (0.0, 3.0, 7.5, 16.0):
        a, b = theirs.at(t), ours.at(t)
        assert np.allclose(b.centres_m[det], a.centres_m[det] @ M3.T, atol=1e-9)
        assert np.allclose(b.radii_m, a.radii_m)


def test_paper_2d_is_the_simulators_case_in_ned() -> None:
    m = load_mission(MISSIONS / "paper_2d.yaml")
    sc = paper_case_2d()
    (leg,) = m.legs_ned
    assert m.dim == 2 and leg.altitude_ned_m == -2.5 and m.altitude_ned_m == -2.5
    assert leg.task.start_m == (1.0, 1.0) and leg.task.t_c_s == 18.0
    det = [j for j, s in enumerate(sc.obstacles.specs) if not isinstance(s.motion, RandomWalk)]
    swap = np.array([[0.0, 1.0], [1.0, 0.0]])
    for t in (0.0, 5.0, 11.0):
        a, b = sc.obstacles.at(t), m.virtual_obstacles.at(t)
        assert np.allclose(b.centres_m[det], a.centres_m[det] @ swap, atol=1e-9)
        assert np.allclose(b.radii_m, a.radii_m)


def test_dense_60_simulated_for_the_fake() -> None:
    m = load_mission(MISSIONS / "dense_60.yaml")
    assert m.simulated_obstacles.count >= 50 and m.virtual_obstacles.count == 0
    script = ObstacleScript(m.simulated_for_fake())
    for t in (0.0, 4.0, 12.5):
        a, b = m.simulated_obstacles.at(t), script.at(t)
        assert np.array_equal(a.ids, b.ids) and np.allclose(a.centres_m, b.centres_m)


def test_multi_leg_chains_without_transits() -> None:
    m = load_mission(MISSIONS / "multi_leg.yaml")
    assert len(m.legs_ned) == 3
    assert [leg.needs_transit for leg in m.legs_ned[1:]] == [False, False]
    assert [leg.nominal_start_s for leg in m.legs_ned] == [0.0, 14.0, 28.0]
    assert all(leg.stay_s > 0 for leg in m.legs_ned)


def test_first_flight_no_transit_and_small() -> None:
    m = load_mission(MISSIONS / "first_flight.yaml")
    assert m.mission.vehicle.profile == "first_flight" and m.notes == ()
    fence = m.geofence_ned
    assert fence is not None
    assert max(h - lo for lo, h in zip(fence.lo_m, fence.hi_m, strict=True)) <= 6.0
    assert 2.0 <= -m.legs_ned[0].task.start_m[2] <= 3.0
    assert m.virtual_obstacles.count == 2


def test_2d_simulated_obstacles_lift_to_the_altitude() -> None:
    text = BASE_2D + ("obstacles:\n  simulated:\n    - {id: 9, kind: bounce, radius_m: 0.3, "
                      "start_m: [4, 2], velocity_mps: [0.1, 0.2], box_min_m: [0, 0], "
                      "box_max_m: [9, 9]}\n")
    m = load_mission_text(text, "m.yaml")
    (o,) = m.simulated_for_fake()
    s3 = ObstacleScript([o]).at(7.0)
    s2 = m.simulated_obstacles.at(7.0)
    assert o.obstacle_id == 9
    assert np.allclose(s3.centres_m[0], [*s2.centres_m[0], -2.5])


def test_overrides_apply_and_none_turns_a_stage_off() -> None:
    text = BASE + ("vehicle:\n  profile: quad_3d\n  overrides:\n    tube: {k1: 0.3}\n"
                   "    guard: null\n")
    m = load_mission_text(text)
    assert m.profile.tube.k1 == 0.3 and m.profile.guard is None


def test_ned_frame_file_is_taken_as_is() -> None:
    text = BASE.replace("name: t\n", "name: t\nframe: ned\n").replace(
        "[1, 1, 1]", "[1, 1, -1]").replace("[8, 8, 8]", "[8, 8, -8]")
    m = load_mission_text(text)
    assert m.legs_ned[0].task.start_m == (1.0, 1.0, -1.0)


# (id, mission text, line, key path, needle): each problem must be reported as
# "m.yaml:LINE: PATH: ..." containing NEEDLE
MALFORMED = [
    ("syntax_error", "name: t\nlegs: [\n  {a: 1\n", 4, "(top level)", "YAML syntax error"),
    ("wrong_type", BASE.replace("t_c_s: 16", "t_c_s: fast"), 5, "legs[0].t_c_s",
     "got 'fast'"),
    ("unknown_key", BASE + "colour: red\n", 6, "colour", "unknown key, got 'red'; allowed: name"),
    ("unknown_nested_key", BASE + "takeoff: {altitude_m: 2, speed: 3}\n", 6, "takeoff.speed",
     "allowed: altitude_m, timeout_s"),
    ("missing_key", BASE.replace("    t_c_s: 16\n", ""), 3, "legs[0].t_c_s",
     "required key missing"),
    ("nan", BASE.replace("t_c_s: 16", "t_c_s: .nan"), 5, "legs[0].t_c_s", "finite"),
    ("negative_radius", BASE.replace("[8, 8, 8], radius_m: 1", "[8, 8, 8], radius_m: -1"), 4,
     "legs[0].target.radius_m", "got -1; allowed: > 0"),
    ("t_c_zero", BASE.replace("t_c_s: 16", "t_c_s: 0"), 5, "legs[0].t_c_s",
     "got 0; allowed: > 0"),
    ("k1_tc_le_1", BASE.replace("t_c_s: 16", "t_c_s: 4.5")
     + "vehicle: {drag_per_s: 0, overrides: {tube: {centre_speed_max_mps: 5}}}\n", 5,
     "legs[0].t_c_s",
     "k1*t_c = 0.2*4.5 = 0.9 must be > 1"),
    ("target_inside_obstacle", BASE + OBST + "{id: 1, kind: constant_velocity, radius_m: 0.5, "
     "start_m: [8, 8, 0], velocity_mps: [0, 0, 0.5]}\n", 4, "legs[0].target.centre_m",
     "target not clear at t_c = 16 s: obstacle id 1"),
    ("start_inside_obstacle", BASE + OBST + "{id: 3, kind: circle, radius_m: 0.5, "
     "centre_m: [1, 1, 1], orbit_radius_m: 0.2, period_s: 4}\n", 3, "legs[0].start.centre_m",
     "start not clear"),
    ("start_outside_geofence", BASE + "geofence: {lo_m: [2, 0, 0], hi_m: [9, 9, 9]}\n", 3,
     "legs[0].start.centre_m", "start centre outside the geofence, got [1.0, 1.0, 1.0]"),
    ("geofence_lo_above_hi", BASE + "geofence: {lo_m: [9, 0, 0], hi_m: [0, 9, 9]}\n", 6,
     "geofence", "lo_m must be < hi_m"),
    ("python_tag", BASE + "extra: !!python/object:os.system ls\n", 6, "extra",
     "YAML tag !!python/object:os.system is not allowed"),
    ("alias_bomb", BOMB, 1, "(top level)", "more than 100000 YAML nodes"),
    ("recursive_alias", "a: &a [1, *a]\n", 1, "a[1]", "recursive alias"),
    ("duplicate_key", BASE + "name: again\n", 6, "name", "duplicate key"),
    ("non_utf8", (BASE + "# caf\xe9\n").encode("latin-1"), 6, "(top level)", "not UTF-8"),
    ("wrong_dims", BASE.replace("[8, 8, 8]", "[8, 8]"), 4, "legs[0].target.centre_m",
     "has 2 components but legs[0].start.centre_m has 3"),
    ("too_many_components", BASE.replace("[8, 8, 8]", "[8, 8, 8, 8]"), 4,
     "legs[0].target.centre_m", "at most 3 item(s)"),
    ("2d_without_altitude", BASE_2D.replace("altitude_m: 2.5\n", ""), 3, "altitude_m",
     "required for a 2D mission"),
    ("log_dir_dotdot", BASE + "log: {dir: ../x}\n", 6, "log.dir",
     "must be a relative path without '..', got '../x'"),
    ("log_dir_absolute", BASE + "log:\n  dir: /var/log\n", 7, "log.dir", "relative path"),
    ("unknown_profile", BASE + "vehicle: {profile: heli}\n", 6, "vehicle.profile",
     "allowed: quad_3d, quad_2d, first_flight"),
    ("bad_override", BASE + "vehicle:\n  overrides:\n    tube:\n      k1: -1\n", 9,
     "vehicle.overrides.tube.k1", "tube.k1 = -1 refused"),
    ("obstacle_wrong_dims", BASE + OBST + "{id: 1, kind: constant_velocity, radius_m: 0.5, "
     "start_m: [4, 4], velocity_mps: [0, 0, 0]}\n", 8, "obstacles.virtual[0].start_m",
     "expected [x, y, z] in metres, got [4, 4]"),
    ("obstacle_unknown_key", BASE + "obstacles:\n  virtual:\n    - id: 1\n      kind: circle\n"
     "      radius_m: 0.5\n      centre_m: [4, 4, 4]\n      orbit_radius_m: 1\n"
     "      period_s: 5\n      colour: 2\n", 14, "obstacles.virtual[0].colour",
     "unknown key for obstacle kind 'circle', got 2; allowed: axis1"),
    ("obstacle_bad_kind", BASE + OBST + "{id: 1, kind: teleport, radius_m: 0.5}\n", 8,
     "obstacles.virtual[0].kind", "got 'teleport'"),
    ("obstacle_duplicate_id", BASE + OBST + "{id: 1, kind: constant_velocity, radius_m: 0.2, "
     "start_m: [4, 0, 4], velocity_mps: [0, 0, 0]}\n  simulated:\n    - {id: 1, kind: "
     "constant_velocity, radius_m: 0.2, start_m: [0, 4, 4], velocity_mps: [0, 0, 0]}\n", 10,
     "obstacles.simulated[0].id", "duplicate obstacle id (also obstacles.virtual[0].id)"),
    ("bounce_start_outside_box", BASE + OBST + "{id: 1, kind: bounce, radius_m: 0.2, "
     "start_m: [5, 0, 4], velocity_mps: [1, 0, 0], box_min_m: [0, 0, 0], "
     "box_max_m: [1, 1, 1]}\n", 8, "obstacles.virtual[0]", "outside its box"),
    ("literal", BASE + "after_last_leg: crash\n", 6, "after_last_leg",
     "got 'crash'; allowed: 'land', 'hold' or 'rtl'"),
    ("no_legs", "name: t\nlegs: []\n", 2, "legs", "at least 1 item(s)"),
    ("top_level_list", "- 1\n- 2\n", 1, "(top level)", "expected a mapping"),
    ("empty_file", "", 1, "(top level)", "empty file"),
    ("too_fast", BASE.replace("t_c_s: 16", "t_c_s: 8"), 5, "legs[0].t_c_s",
     "average speed"),
]


@pytest.mark.parametrize(("text", "line", "path", "needle"),
                         [c[1:] for c in MALFORMED], ids=[c[0] for c in MALFORMED])
def test_malformed_mission_is_located(text: str | bytes, line: int, path: str,
                                      needle: str) -> None:
    with pytest.raises(MissionError) as exc:
        load_mission_text(text, "m.yaml")
    err = exc.value
    assert isinstance(err, ValueError)
    assert str(err).startswith("m.yaml: invalid mission (")
    head = f"m.yaml:{line}: {path}: "
    hits = [p for p in err.problems if p.startswith(head) and needle in p]
    assert hits, f"no problem {head!r}...{needle!r} in:\n{err}"


def test_all_problems_are_reported_at_once_in_line_order() -> None:
    text = BASE.replace("radius_m: 1}\n    t_c_s", "radius_m: -2}\n    t_c_s").replace(
        "t_c_s: 16", "t_c_s: -1") + "frame: up\nbogus: 1\n"
    with pytest.raises(MissionError) as exc:
        load_mission_text(text, "m.yaml")
    lines = [int(p.split(":")[1]) for p in exc.value.problems]
    assert len(exc.value.problems) == 4 and lines == sorted(lines) == [4, 5, 6, 7]


def test_big_file_refused_before_parsing(tmp_path: Path) -> None:
    p = tmp_path / "big.yaml"
    p.write_bytes(BASE.encode() + b"#" + b"x" * (2 * MAX_FILE_BYTES) + b"\n")
    with pytest.raises(MissionError) as exc:
        load_mission(p)
    assert exc.value.problems == (
        f"{p}:1: (top level): file too large ({p.stat().st_size} bytes); "
        f"allowed: at most {MAX_FILE_BYTES} bytes",)
    with pytest.raises(MissionError, match="file too large"):
        load_mission_text(p.read_bytes(), "m.yaml")


def test_non_utf8_file(tmp_path: Path) -> None:
    p = tmp_path / "latin.yaml"
    p.write_bytes(BASE.encode() + "name2: caf\xe9\n".encode("latin-1"))
    with pytest.raises(MissionError) as exc:
        load_mission(p)
    assert exc.value.problems[0].startswith(f"{p}:6: (top level): not UTF-8")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(MissionError, match="cannot read the file"):
        load_mission(tmp_path / "nope.yaml")


def test_merge_keys_and_anchors_are_fine_and_located() -> None:
    text = ("name: t\nball: &b {centre_m: [1, 1, 1], radius_m: 1}\n"
            "legs:\n  - start: *b\n    target: {<<: *b, centre_m: [8, 8, 8], radius_m: -3}\n"
            "    t_c_s: 16\n")
    with pytest.raises(MissionError) as exc:
        load_mission_text(text, "m.yaml")
    probs = exc.value.problems
    assert any(p.startswith("m.yaml:2: ball: unknown key") for p in probs)
    assert any(p.startswith("m.yaml:5: legs[0].target.radius_m:") for p in probs)


def test_speed_plan_must_be_feasible_under_drag() -> None:
    """Holding the centre's top speed against linear drag costs k·v of acceleration (PX4 does
    not compensate it); more than half the horizontal limit is refused, located."""
    ok = load_mission_text(BASE + "vehicle: {profile: quad_3d, drag_per_s: 1.0}\n", "d.yaml")
    assert ok.mission.vehicle.drag_per_s == 1.0
    with pytest.raises(MissionError) as exc:  # quad_3d: 2.0 · 1.5 = 3.0 > 0.5 · 5.0
        load_mission_text(BASE + "vehicle: {profile: quad_3d, drag_per_s: 2.0}\n", "d.yaml")
    msg = str(exc.value)
    assert "d.yaml:6: vehicle.drag_per_s: speed plan infeasible under drag" in msg
    assert "allowed: centre_speed_max_mps ≤ 1.25 m/s" in msg
    text = (BASE + "vehicle:\n  profile: quad_3d\n  overrides:\n    tube: "
            "{centre_speed_max_mps: 2.6}\n")
    with pytest.raises(MissionError) as exc:  # 1.0 · 2.6 > 2.5: located at the override
        load_mission_text(text, "o.yaml")
    assert "o.yaml:9: vehicle.overrides.tube.centre_speed_max_mps: speed plan infeasible" \
        in str(exc.value)
