"""Signing keys and the separate obstacle link in missions: the key file is read and checked
once at load (exists, owner-only, 32 bytes / 64 hex, through symlinks too), every problem is
located, and the key never shows in a repr or an error message."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from stt_offboard.mission import cli
from stt_offboard.mission.loader import MissionError, load_mission, resolve_declared_path

SHORT = Path(__file__).resolve().parents[1] / "runtime" / "data" / "short.yaml"
KEY = bytes(range(0xA0, 0xC0))
OTHER = bytes(range(0x10, 0x30))


def _key_file(path: Path, key: bytes = KEY, mode: int = 0o600, raw: bool = False) -> Path:
    path.write_bytes(key if raw else key.hex().encode() + b"\n")
    path.chmod(mode)
    return path


def _mission(tmp_path: Path, extra: str, name: str = "m.yaml") -> Path:
    text = SHORT.read_text().replace("log:\n", extra + "log:\n", 1)
    p = tmp_path / name
    p.write_text(text)
    return p


SIGNED = "connection:\n  signing: {key_file: k.key, link_id: 7}\n"


def test_signed_mission_loads_key_once_and_hides_it(tmp_path: Path) -> None:
    _key_file(tmp_path / "k.key")
    m = load_mission(_mission(tmp_path, SIGNED))
    sig = m.autopilot_signing
    assert sig is not None and sig.key == KEY and sig.link_id == 7 and sig.require_signed
    assert m.obstacle_signing is None
    for text in (repr(m), repr(sig), str(m.mission)):
        assert KEY.hex() not in text and repr(KEY) not in text


def test_raw_32_byte_key_and_absolute_path(tmp_path: Path) -> None:
    key = _key_file(tmp_path / "raw.key", raw=True)
    m = load_mission(_mission(tmp_path, f"connection:\n  signing: {{key_file: {key}}}\n"))
    assert m.autopilot_signing is not None and m.autopilot_signing.key == KEY


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o620])
def test_group_or_world_accessible_key_refused_by_check(tmp_path: Path, mode: int) -> None:
    _key_file(tmp_path / "k.key", mode=mode)
    path = _mission(tmp_path, SIGNED)
    out, err = io.StringIO(), io.StringIO()
    assert cli.check(str(path), out=out, err=err) == cli.EXIT_INVALID == 2
    line = f"{path}:18: connection.signing.key_file: signing key file {tmp_path / 'k.key'}"
    text = err.getvalue()
    assert line in text and f"(mode {mode:04o})" in text and "chmod 600" in text, text
    assert KEY.hex() not in text and out.getvalue() == ""


def test_symlink_to_group_readable_key_refused(tmp_path: Path) -> None:
    _key_file(tmp_path / "target.key", mode=0o640)
    (tmp_path / "k.key").symlink_to(tmp_path / "target.key")
    with pytest.raises(MissionError) as e:
        load_mission(_mission(tmp_path, SIGNED))
    assert "(through a symlink) is accessible by group or others (mode 0640)" in str(e.value)
    (tmp_path / "target.key").chmod(0o600)  # the target's mode is what counts
    assert load_mission(_mission(tmp_path, SIGNED)).autopilot_signing is not None


@pytest.mark.parametrize(("content", "what"), [
    (b"00" * 31 + b"\n", "expected 32 raw bytes or 64 hex digits, got 63 bytes"),
    (b"zz" * 32, "got 64 bytes"),
])
def test_malformed_key_refused_without_echoing_it(tmp_path: Path, content: bytes,
                                                  what: str) -> None:
    k = tmp_path / "k.key"
    k.write_bytes(content)
    k.chmod(0o600)
    with pytest.raises(MissionError) as e:
        load_mission(_mission(tmp_path, SIGNED))
    msg = str(e.value)
    assert ":18: connection.signing.key_file:" in msg and what in msg
    assert content.decode().strip() not in msg


def test_missing_key_and_escaping_path_located(tmp_path: Path) -> None:
    sub = tmp_path / "missions"
    sub.mkdir()
    _key_file(tmp_path / "outside.key")  # exists, owner-only, but outside the mission dir
    with pytest.raises(MissionError) as e:
        load_mission(_mission(sub, "connection:\n  signing: {key_file: ../outside.key}\n"))
    assert "connection.signing.key_file: a relative path may not leave the mission file's " \
           "directory, got '../outside.key'" in str(e.value)
    with pytest.raises(MissionError) as e:
        load_mission(_mission(sub, "connection:\n  signing: {key_file: nope.key}\n"))
    assert f"signing key file {sub / 'nope.key'} cannot be read" in str(e.value)


def test_resolve_declared_path_rule(tmp_path: Path) -> None:
    assert resolve_declared_path("a/b.key", tmp_path) == tmp_path / "a" / "b.key"
    assert resolve_declared_path("a/../b.key", tmp_path) == tmp_path / "b.key"
    assert resolve_declared_path("/etc/k.key", tmp_path) == Path("/etc/k.key")
    for bad in ("../k.key", "a/../../k.key"):
        with pytest.raises(ValueError, match="may not leave"):
            resolve_declared_path(bad, tmp_path)


def test_unsigned_allowed_names_checked(tmp_path: Path) -> None:
    _key_file(tmp_path / "k.key")
    m = load_mission(_mission(tmp_path, "connection:\n  signing: {key_file: k.key, "
                                        "unsigned_allowed: [RADIO_STATUS, HEARTBEAT]}\n"))
    assert m.autopilot_signing is not None
    assert m.autopilot_signing.unsigned_allowed_msg_ids == frozenset({109, 0})
    with pytest.raises(MissionError) as e:
        load_mission(_mission(tmp_path, "connection:\n  signing: {key_file: k.key, "
                                        "unsigned_allowed: [RADIO_STATUS, NOT_A_MSG]}\n"))
    assert "connection.signing.unsigned_allowed[1]: unknown MAVLink message name, got " \
           "'NOT_A_MSG'" in str(e.value)


OBS_LINK = ("obstacles:\n  mavlink:\n    sources: [[1, 196]]\n    connection:\n"
            "      address: udpin:0.0.0.0:14541\n      signing: {key_file: o.key}\n")


def test_obstacle_link_with_its_own_key(tmp_path: Path) -> None:
    _key_file(tmp_path / "o.key", OTHER)
    m = load_mission(_mission(tmp_path, OBS_LINK))
    assert m.autopilot_signing is None
    assert m.obstacle_signing is not None and m.obstacle_signing.key == OTHER
    conn = m.mission.obstacles.mavlink.connection
    assert conn is not None and conn.address == "udpin:0.0.0.0:14541"


def test_obstacle_link_problems_located(tmp_path: Path) -> None:
    _key_file(tmp_path / "o.key", OTHER, mode=0o644)
    text = OBS_LINK.replace("udpin:0.0.0.0:14541", "udpin:0.0.0.0:14540")  # = autopilot's
    with pytest.raises(MissionError) as e:
        load_mission(_mission(tmp_path, text))
    msg = str(e.value)
    assert "obstacles.mavlink.connection.address: the obstacle link must not be the " \
           "autopilot link" in msg
    assert "obstacles.mavlink.connection.signing.key_file: signing key file" in msg
    assert "(mode 0644)" in msg
    with pytest.raises(MissionError) as e:
        load_mission(_mission(tmp_path, OBS_LINK.replace("udpin:0.0.0.0:14541", "bogus")))
    assert "obstacles.mavlink.connection.address: bad link address" in str(e.value)


def test_no_signing_keys_by_default() -> None:
    m = load_mission(SHORT)
    assert m.autopilot_signing is None and m.obstacle_signing is None
    assert m.mission.connection.signing is None
    assert m.mission.obstacles.mavlink.connection is None
