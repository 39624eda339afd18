"""tools/fidelity.py: the probe against the fake PX4 equals the checked-in golden report (so the
fake's behaviour cannot drift unnoticed), and --compare flags what is beyond tolerance."""

from __future__ import annotations

import copy
import json

import pytest

from stt_offboard.runtime.clock import run
from tools import fidelity


@pytest.fixture(scope="module")
def golden() -> dict:
    return json.loads(fidelity.GOLDEN_FAKE.read_text(encoding="utf-8"))


def test_probe_against_fake_matches_golden(golden: dict) -> None:
    rep = run(fidelity.probe_fake(), "fast")  # the fake runs in the same (virtual-time) loop
    text, n = fidelity.format_comparison(golden, rep, "golden", "now", only_diff=True)
    assert rep["reached"] == "done", text
    assert n == 0, ("the fake PX4 no longer behaves as tools/fidelity_golden_fake.json says; "
                    "if intended, regenerate it: python3 tools/fidelity.py --fake -o "
                    f"tools/fidelity_golden_fake.json\n{text}")
    # The golden file itself says what the fake is known to do (facts file, docs/fake_px4.md).
    assert [a["result"] for a in golden["commands"]["offboard_armed_no_stream"]["acks"]] == [
        "ACCEPTED", "TEMPORARILY_REJECTED"]
    assert golden["params"]["COM_OBL_RC_ACT"]["raw_hex"] == "05000000"  # bytewise INT32
    assert golden["offboard_loss"]["hold"]["mode"] == "AUTO.LOITER"
    assert golden["offboard_loss"]["land"]["mode"] == "AUTO.LAND"


def test_compare_flags_only_what_is_beyond_tolerance(golden: dict) -> None:
    b = copy.deepcopy(golden)
    b["accel_response"]["step_x_vx_after_1s_mps"] += 0.05  # within ±0.1
    b["rates_hz"]["ATTITUDE"] *= 1.1  # within ±15 % (+1 Hz)
    b["label"] = "something else"  # ignored
    assert fidelity.format_comparison(golden, b)[1] == 0
    b["accel_response"]["hover_dz_ned_m"] -= 2.0  # beyond ±0.15 m
    b["commands"]["arm"]["acks"][0]["result"] = "DENIED"  # exact
    b["rates_hz"]["OPEN_DRONE_ID_SYSTEM"] = 1.0  # only in one report (the fake sends none)
    del b["land"]["to_disarmed_s"]
    rows = {r[0]: r[3] for r in fidelity.compare(golden, b)}
    flagged = {p for p, bad in rows.items() if bad}
    assert flagged == {"accel_response.hover_dz_ned_m", "commands.arm.acks[0].result",
                       "rates_hz.OPEN_DRONE_ID_SYSTEM", "land.to_disarmed_s"}


def test_tolerance_table_covers_ack_timing_and_sequences() -> None:
    assert fidelity.tolerance_for("commands.arm.acks[1].dt_ms").abs == 30.0
    assert fidelity.tolerance_for("commands.arm.acks[1].result") == fidelity.Tol()
    assert fidelity.tolerance_for("heartbeat_sequence[3][0]") == fidelity.Tol()
    assert fidelity.tolerance_for("statustext[0]").ignore


def test_cli_compare_exit_codes(tmp_path, capsys, golden: dict) -> None:
    a = tmp_path / "a.json"
    a.write_text(json.dumps(golden))
    assert fidelity.main(["--compare", str(a), str(a)]) == 0
    assert "0 difference(s)" in capsys.readouterr().out
    b = copy.deepcopy(golden)
    b["offboard_loss"]["hold"]["mode"] = "POSCTL"
    (tmp_path / "b.json").write_text(json.dumps(b))
    assert fidelity.main(["--compare", str(a), str(tmp_path / "b.json")]) == 1
    assert "offboard_loss.hold.mode" in capsys.readouterr().out
    (tmp_path / "bad.json").write_text("{\n nope")
    with pytest.raises(SystemExit, match=r"bad.json:2: not JSON"):
        fidelity.main(["--compare", str(a), str(tmp_path / "bad.json")])
    with pytest.raises(SystemExit):
        fidelity.main(["--connect", "x", "--fake"])  # mutually exclusive
    assert fidelity.main(["--connect", "udpin:127.0.0.1:notaport"]) == 2
