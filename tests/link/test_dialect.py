"""The generated dialect: our message ids are free, the copied message matches ArduPilot's,
and the cache is keyed, atomic and survives concurrent generation or an unwritable root."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega

from stt_offboard.link import dialect as d
from stt_offboard.link.codec import MavlinkCodec

PYMAVLINK_XML = d._pymavlink_xml_dir()


def _public_message_ids() -> dict[int, str]:
    ids: dict[int, str] = {}
    for xml in sorted(PYMAVLINK_XML.glob("*.xml")):
        for mid in re.findall(r'<message id="(\d+)"', xml.read_text(encoding="utf-8")):
            ids[int(mid)] = xml.name
    return ids


def test_stt_obstacle_id_is_free_in_every_public_dialect() -> None:
    ids = _public_message_ids()
    assert len(ids) > 300  # the scan really read the dialects
    assert d.MSG_ID_STT_OBSTACLE not in ids
    assert ids[d.MSG_ID_OBSTACLE_DISTANCE_3D] == "ardupilotmega.xml"


def test_our_enum_names_do_not_collide() -> None:
    names = set()
    for xml in PYMAVLINK_XML.glob("*.xml"):
        names |= set(re.findall(r'<enum name="(\w+)"', xml.read_text(encoding="utf-8")))
    ours = set(re.findall(r'<enum name="(\w+)"', d.DIALECT_XML.read_text(encoding="utf-8")))
    assert ours == {"STT_OBSTACLE_ACTION"}
    assert not ours & names


def test_dialect_has_common_and_our_messages() -> None:
    m = d.load_dialect()
    assert m.MAVLINK_MSG_ID_STT_OBSTACLE == d.MSG_ID_STT_OBSTACLE
    assert m.MAVLINK_MSG_ID_OBSTACLE_DISTANCE_3D == d.MSG_ID_OBSTACLE_DISTANCE_3D
    assert m.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED == 84
    assert m.STT_OBSTACLE_ACTION_REMOVE == 2
    assert d.load_dialect() is m  # cached per process


def test_obstacle_distance_3d_wire_compatible_with_ardupilotmega() -> None:
    m = d.load_dialect()
    ours, theirs = (
        m.MAVLink_obstacle_distance_3d_message,
        ardupilotmega.MAVLink_obstacle_distance_3d_message,
    )
    assert ours.crc_extra == theirs.crc_extra
    assert ours.fieldnames == theirs.fieldnames
    assert ours.fieldtypes == theirs.fieldtypes
    apm = ardupilotmega.MAVLink(None, 1, 1)
    frame = apm.obstacle_distance_3d_encode(1234, 0, 1, 7, 1.5, -2.0, 0.25, 0.1, 20.0).pack(apm)
    (msg,) = MavlinkCodec(255, 190).receive(frame)
    assert msg.get_type() == "OBSTACLE_DISTANCE_3D"
    assert (msg.obstacle_id, msg.x, msg.y, msg.z) == (7, 1.5, -2.0, 0.25)


def test_dialect_xml_validates_against_mavlink_schema() -> None:
    from lxml import etree  # pymavlink depends on lxml: no skip

    schema = etree.XMLSchema(
        etree.parse(str(PYMAVLINK_XML.parent.parent / "generator" / "mavschema.xsd"))
    )
    assert schema.validate(etree.parse(str(d.DIALECT_XML))), schema.error_log


def _files() -> dict[str, bytes]:
    return d._xml_closure(d.DIALECT_XML, PYMAVLINK_XML)


def test_xml_closure_follows_includes() -> None:
    assert {"stt.xml", "common.xml", "standard.xml", "minimal.xml"} <= set(_files())


def test_cache_key_changes_with_any_input() -> None:
    files = _files()
    key = d._cache_key(files)
    assert d._cache_key(dict(files)) == key
    changed = dict(files, **{"common.xml": files["common.xml"] + b"\n"})
    assert d._cache_key(changed) != key


def test_generation_is_cached_and_leaves_no_temp_dirs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("STT_OFFBOARD_DIALECT_CACHE", str(tmp_path))
    first = d._ensure_generated(_files(), "stt.xml")
    assert first.parent.parent == tmp_path and first.exists()
    mtime = first.stat().st_mtime_ns
    assert d._ensure_generated(_files(), "stt.xml") == first
    assert first.stat().st_mtime_ns == mtime  # reused, not regenerated
    assert [p.name for p in tmp_path.iterdir()] == [first.parent.name]


def test_unwritable_cache_falls_back_to_temp_dir(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("x")
    monkeypatch.setenv("STT_OFFBOARD_DIALECT_CACHE", str(blocker / "cache"))
    path = d._ensure_generated(_files(), "stt.xml")
    assert path.exists() and blocker not in path.parents


def test_two_processes_generating_at_once(tmp_path: Path) -> None:
    script = (
        "from stt_offboard.link import dialect as d\n"
        "files = d._xml_closure(d.DIALECT_XML, d._pymavlink_xml_dir())\n"
        "p = d._ensure_generated(files, 'stt.xml')\n"
        "import importlib.util; s = importlib.util.spec_from_file_location('x', p)\n"
        "m = importlib.util.module_from_spec(s); s.loader.exec_module(m); print(p)\n"
    )
    env = {"STT_OFFBOARD_DIALECT_CACHE": str(tmp_path), "PATH": "/usr/bin:/bin"}
    procs = [
        subprocess.Popen([sys.executable, "-c", script], env=env, stdout=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=60)[0].strip() for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert len(set(outs)) == 1
    assert [p.name for p in tmp_path.iterdir()] == [Path(outs[0]).parent.name]
