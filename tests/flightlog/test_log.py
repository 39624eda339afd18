"""Flight log: round trip, a killed writer, events and summary, bad input."""

from __future__ import annotations

import datetime as dt
import enum
import json
import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from stt_offboard.flightlog import (
    FlightLogError,
    FlightLogWriter,
    new_log_dir,
    read_flight_log,
)
from stt_offboard.flightlog.writer import EVENTS_FILE, MISSION_FILE, SUMMARY_FILE, TICKS_FILE
from stt_offboard.link.px4_modes import OFFBOARD

COLS = ["t_s", "mission_t_s", "state", "pos_n_m", "radius_m", "tick_us"]
MISSION = "name: test\nt_c_s: 10\n"


def rows(n: int) -> list[dict[str, float]]:
    out = []
    for i in range(n):
        r: dict[str, float] = {"t_s": 1000.0 + 0.02 * i, "mission_t_s": 0.02 * i,
                               "state": i % 4, "pos_n_m": math.sin(i) * 3.0,
                               "radius_m": 1.0 / (i + 1), "tick_us": 123.456 + i}
        if i % 5 == 0:
            del r["radius_m"]  # missing → NaN
        out.append(r)
    return out


def test_round_trip(tmp_path) -> None:
    d = tmp_path / "log"
    rs = rows(200)
    with FlightLogWriter(d, COLS, MISSION) as w:
        for r in rs:
            w.tick(r)
        w.summary({"ok": True})
    log = read_flight_log(d)
    assert log.columns == tuple(COLS)
    assert len(log) == 200
    assert log.mission_text == MISSION
    for c in COLS:
        expected = np.array([r.get(c, math.nan) for r in rs])
        np.testing.assert_allclose(log.ticks[c], expected, atol=5e-7, equal_nan=True)
    assert np.isnan(log.ticks["radius_m"][::5]).all()
    assert log.summary == {"ok": True}
    assert np.all(np.diff(log.ticks["t_s"]) > 0)


def test_non_finite_values_are_empty_cells(tmp_path) -> None:
    d = tmp_path / "log"
    with FlightLogWriter(d, COLS, MISSION) as w:
        w.tick({"t_s": 1.0, "state": math.inf, "pos_n_m": -math.inf, "radius_m": math.nan,
                "tick_us": np.float64(2.5)})
    assert (d / TICKS_FILE).read_text().splitlines()[1] == "1.000000,,,,,2.500000"
    log = read_flight_log(d)
    assert np.isnan([log.ticks[c][0] for c in COLS[1:5]]).all()


def test_csv_opens_in_numpy_genfromtxt_and_csv_module(tmp_path) -> None:
    d = tmp_path / "log"
    with FlightLogWriter(d, COLS, MISSION) as w:
        for r in rows(20):
            w.tick(r)
    arr = np.genfromtxt(d / TICKS_FILE, delimiter=",", names=True)
    assert arr.dtype.names == tuple(COLS)
    assert arr.shape == (20,)
    assert math.isnan(arr["radius_m"][0]) and arr["radius_m"][1] == pytest.approx(0.5)
    text = (d / TICKS_FILE).read_text()
    # PlotJuggler types a column from its first non-empty cell: plain decimals only
    assert "e" not in text.split("\n", 1)[1] and "nan" not in text


def test_csv_opens_in_pandas(tmp_path) -> None:
    pd = pytest.importorskip("pandas")
    d = tmp_path / "log"
    with FlightLogWriter(d, COLS, MISSION) as w:
        for r in rows(20):
            w.tick(r)
    df = pd.read_csv(d / TICKS_FILE)
    assert list(df.columns) == COLS
    assert df["radius_m"].isna().sum() == 4


def test_killed_writer_is_readable_up_to_the_last_complete_row(tmp_path) -> None:
    d = tmp_path / "log"
    script = textwrap.dedent(f"""
        import os, signal
        from stt_offboard.flightlog import FlightLogWriter
        w = FlightLogWriter({str(d)!r}, {COLS!r}, "m: 1\\n")
        for i in range(137):
            w.tick({{"t_s": float(i), "pos_n_m": i * 0.5}})
            if i == 50:
                w.event(float(i), "mode", mode="OFFBOARD")
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    res = subprocess.run([sys.executable, "-c", script], check=False)
    assert res.returncode == -9
    # and a kill in the middle of a row write: an unfinished last line
    with (d / TICKS_FILE).open("a") as f:
        f.write("137.000000,nan,1.0")
    with (d / EVENTS_FILE).open("a") as f:
        f.write('{"t_s": 137.0, "ki')
    log = read_flight_log(d)
    assert len(log) == 137
    np.testing.assert_array_equal(log.ticks["t_s"], np.arange(137.0))
    np.testing.assert_allclose(log.ticks["pos_n_m"], np.arange(137.0) * 0.5)
    assert np.isnan(log.ticks["state"]).all()
    assert log.summary is None
    assert log.events == [{"t_s": 50.0, "kind": "mode", "mode": "OFFBOARD"}]


class Mode(enum.Enum):
    OFFBOARD = 1


def test_events_and_summary(tmp_path) -> None:
    d = tmp_path / "log"
    with FlightLogWriter(d, COLS, MISSION) as w:
        w.tick({"t_s": 1.0})
        w.event(1.0, "mode_change", mode=Mode.OFFBOARD, armed=True)
        w.event(1.5, "ack", command=176, result=np.int64(0), where=np.array([1.0, 2.0]))
        w.event(2.0, "fault", value=math.nan, nested={"a": (1, 2)})
        w.summary({"reached": True, "min_clearance_m": np.float64(0.42), "bad": math.inf})
    # events.jsonl is strict JSON, one object per line
    lines = (d / EVENTS_FILE).read_text().splitlines()
    assert [json.loads(x)["kind"] for x in lines] == ["mode_change", "ack", "fault"]
    log = read_flight_log(d)
    assert log.events[0] == {"t_s": 1.0, "kind": "mode_change", "mode": "OFFBOARD",
                             "armed": True}
    assert log.events[1]["result"] == 0 and log.events[1]["where"] == [1.0, 2.0]
    assert log.events[2]["value"] is None and log.events[2]["nested"] == {"a": [1, 2]}
    assert log.events_of("ack") == [log.events[1]]
    assert log.summary == {"reached": True, "min_clearance_m": 0.42, "bad": None}
    assert not (d / (SUMMARY_FILE + ".tmp")).exists()
    assert (d / MISSION_FILE).read_text() == MISSION


def test_exception_in_the_block_is_logged_and_leaves_no_summary(tmp_path) -> None:
    d = tmp_path / "log"
    with pytest.raises(RuntimeError), FlightLogWriter(d, COLS, MISSION) as w:
        w.tick({"t_s": 1.0})
        raise RuntimeError("supervisor died")
    log = read_flight_log(d)
    assert log.summary is None
    assert log.events[-1]["kind"] == "log_closed_by_exception"
    assert log.events[-1]["message"] == "supervisor died"


def test_unknown_column_is_refused_at_the_first_row(tmp_path) -> None:
    with FlightLogWriter(tmp_path / "log", COLS, MISSION) as w, pytest.raises(
            ValueError, match=r"row 1: unknown columns \['pos_x_m'\]"):
        w.tick({"t_s": 0.0, "pos_x_m": 1.0})


def test_non_numeric_value_is_refused(tmp_path) -> None:
    with FlightLogWriter(tmp_path / "log", COLS, MISSION) as w, pytest.raises(
            ValueError, match="state"):
        w.tick({"t_s": 0.0, "state": "OFFBOARD"})  # type: ignore[dict-item]


@pytest.mark.parametrize("cols, match", [
    (["pos_n_m", "t_s"], "start with 't_s'"),
    (["t_s", "pos n"], "not an identifier"),
    (["t_s", "a", "a"], "repeated"),
])
def test_bad_columns_are_refused(tmp_path, cols, match) -> None:
    with pytest.raises(ValueError, match=match):
        FlightLogWriter(tmp_path / "log", cols, MISSION)


def test_existing_log_is_never_overwritten(tmp_path) -> None:
    FlightLogWriter(tmp_path / "log", COLS, MISSION).close()
    with pytest.raises(FileExistsError):
        FlightLogWriter(tmp_path / "log", COLS, MISSION)


def test_malformed_log_names_file_and_line(tmp_path) -> None:
    d = tmp_path / "log"
    with FlightLogWriter(d, COLS, MISSION) as w:
        w.tick({"t_s": 0.0})
        w.tick({"t_s": 1.0})
    text = (d / TICKS_FILE).read_text().replace("1.000000,", "1.0x,", 1)
    (d / TICKS_FILE).write_text(text)
    with pytest.raises(FlightLogError, match=r"ticks.csv:3: .*1.0x"):
        read_flight_log(d)
    with pytest.raises(FlightLogError, match="not a flight log"):
        read_flight_log(tmp_path)


def test_new_log_dir_name_and_uniqueness(tmp_path) -> None:
    when = dt.datetime(2025, 3, 4, 5, 6, 7, tzinfo=dt.UTC)
    p = new_log_dir(tmp_path, "crossing obstacles/3d", when)
    assert p.name == "20250304T050607Z_crossing-obstacles-3d"
    p.mkdir()
    assert new_log_dir(tmp_path, "crossing obstacles/3d", when).name.endswith("-3d-2")


def test_create_names_the_directory_and_events_take_project_types(tmp_path) -> None:
    when = dt.datetime(2025, 1, 2, 3, 4, 5, tzinfo=dt.UTC)
    with FlightLogWriter.create(tmp_path, "hover test", ["t_s"], MISSION, utc=when) as w:
        w.event(1.0, "mode", mode=OFFBOARD, error=RuntimeError("x"), where=tmp_path)
    assert w.path == tmp_path / "20250102T030405Z_hover-test"
    ev = read_flight_log(w.path).events[0]
    assert ev["mode"] == str(OFFBOARD) and ev["error"] == "x" and ev["where"] == str(tmp_path)
