"""Hostile mission files (issue 18, "Hostile input: missions" and "Mission files cannot reach
outside"): every file of ``tests/mission/corpus/`` is refused, located; a few also through the
real ``stt-offboard check`` process (exit 2, message on stderr); ``fly`` with one never sends a
datagram; no YAML construct runs code or reads a file; referenced paths stay where declared.

Each corpus file's first line is ``# expect: LINE: KEY.PATH: FRAGMENT``: some problem must
start with ``FILE:LINE: KEY.PATH`` (a prefix, for the deep-nesting paths) and contain FRAGMENT
after it. The 50 MB file is generated into tmp_path, never committed.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from stt_offboard.mission.loader import (
    MAX_FILE_BYTES,
    MissionError,
    load_mission,
    load_mission_text,
    resolve_declared_path,
)

HERE = Path(__file__).resolve().parent
CORPUS = HERE / "corpus"
FILES = sorted(CORPUS.glob("*.yaml"))
MISSIONS = HERE.parents[1] / "missions"
EXPECT_RE = re.compile(r"^\ufeff?# expect: (\d+): (.+?): (.+)$")
VALID = ("name: ok\nlegs:\n  - start: {centre_m: [1, 1, 1], radius_m: 1}\n"
         "    target: {centre_m: [8, 8, 8], radius_m: 1}\n    t_c_s: 16\n")
# For the subprocess checks: the bomb, code execution, bad bytes, a semantic (core) failure.
VIA_CHECK = ("billion_laughs", "tag_python_object_apply", "non_utf8", "target_inside_obstacle")


def _expectation(path: Path) -> tuple[int, str, str]:
    first = path.read_bytes().split(b"\n", 1)[0].decode("utf-8")
    m = EXPECT_RE.match(first)
    assert m, f"{path.name}: first line must be '# expect: LINE: KEY.PATH: FRAGMENT'"
    return int(m.group(1)), m.group(2), m.group(3)


def _assert_located(problems: tuple[str, ...] | list[str], src: str, line: int, key: str,
                    fragment: str) -> None:
    head = f"{src}:{line}: {key}"
    hits = [p for p in problems if p.startswith(head) and fragment in p[len(head):]]
    assert hits, f"no problem {head!r} ... {fragment!r} in:\n" + "\n".join(problems)


def _check_cmd() -> list[str]:
    """The installed console script when it is there (what an operator runs), else -m."""
    script = Path(sys.executable).parent / "stt-offboard"
    return [str(script)] if script.exists() else [sys.executable, "-m", "stt_offboard.cli"]


@pytest.fixture(scope="module")
def big_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 50 MB mission: a valid head, then one comment line (sparse-free, real bytes)."""
    p = tmp_path_factory.mktemp("big") / "fifty_mb.yaml"
    with p.open("wb") as f:
        f.write(VALID.encode() + b"#")
        chunk = b"x" * (1 << 20)
        for _ in range(50):
            f.write(chunk)
        f.write(b"\n")
    return p


def test_corpus_size_and_every_file_has_an_expectation() -> None:
    assert len(FILES) >= 30
    for p in FILES:
        _expectation(p)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_corpus_file_refused_located(path: Path) -> None:
    line, key, fragment = _expectation(path)
    with pytest.raises(MissionError) as exc:
        load_mission(path)
    assert str(exc.value).startswith(f"{path}: invalid mission (")
    _assert_located(exc.value.problems, str(path), line, key, fragment)


def test_fifty_mb_file_refused_before_reading(big_file: Path) -> None:
    size = big_file.stat().st_size
    assert size > 50 * (1 << 20) > MAX_FILE_BYTES
    with pytest.raises(MissionError) as exc:
        load_mission(big_file)
    assert exc.value.problems == (f"{big_file}:1: (top level): file too large ({size} bytes); "
                                  f"allowed: at most {MAX_FILE_BYTES} bytes",)


def test_a_leading_bom_is_allowed_and_keeps_lines() -> None:
    """YAML allows a byte-order mark at the start (editors on Windows write one): the file
    loads, and the corpus's bom_then_error shows its lines are not shifted."""
    m = load_mission_text(("\ufeff" + VALID).encode(), "bom.yaml")
    assert m.mission.name == "ok"


def test_no_yaml_construct_runs_code_or_reads_a_file(tmp_path: Path) -> None:
    sentinel = tmp_path / "pwned"
    secret = tmp_path / "secret.txt"
    secret.write_text("TOP-SECRET-42\n")
    tag = "is not allowed"
    hostile = [  # (extra YAML, what the refusal says)
        (f'x: !!python/object/apply:os.system ["touch {sentinel}"]\n', tag),
        (f'x: !!python/object/new:subprocess.Popen [["touch", "{sentinel}"]]\n', tag),
        (f"x: !!python/object/apply:builtins.open [{secret}]\n", tag),
        ("x: !!python/name:os.system\n", tag),
        ("x: !!python/module:os\n", tag),
        (f"x: !p!object/apply:os.system [touch {sentinel}]\n", tag),  # with a %TAG directive
        (f"x: !include {secret}\n", tag),
        (f"<<: !include {secret}\n", "a merge key (<<) needs a mapping"),
        (f"x: !!binary {secret}\n", tag),
    ]
    for i, (extra, says) in enumerate(hostile):
        text = VALID + extra
        if "!p!" in extra:
            text = "%TAG !p! tag:yaml.org,2002:python/\n---\n" + text
        with pytest.raises(MissionError) as exc:
            load_mission_text(text, f"h{i}.yaml")
        msg = str(exc.value)
        assert says in msg, msg
        assert "TOP-SECRET-42" not in msg
    assert not sentinel.exists()


def test_resolve_declared_path_rule(tmp_path: Path) -> None:
    """Relative: against the mission file's directory, never out of it with '..'; absolute:
    as declared by the operator; NUL and '~' refused (ValueError, the caller locates it)."""
    d = tmp_path / "m"
    assert resolve_declared_path("keys/k.bin", d) == d / "keys" / "k.bin"
    assert resolve_declared_path("keys/../k.bin", d) == d / "k.bin"  # stays inside
    assert resolve_declared_path("/etc/stt/k.bin", d) == Path("/etc/stt/k.bin")
    for bad in ("../k.bin", "keys/../../k.bin", "..", "a/b/../../../c"):
        with pytest.raises(ValueError, match="may not leave the mission file's directory"):
            resolve_declared_path(bad, d)
    with pytest.raises(ValueError, match="NUL"):
        resolve_declared_path("k\x00.bin", d)
    with pytest.raises(ValueError, match="'~' is not expanded"):
        resolve_declared_path("~/k.bin", d)


def test_key_file_resolves_against_the_mission_directory(tmp_path: Path) -> None:
    """The loader uses the rule with the file's directory, not the working directory: a key
    next to the mission loads wherever the process runs; one '..' above it is refused."""
    (tmp_path / "m").mkdir()
    key = tmp_path / "m" / "k.key"
    key.write_bytes(bytes(range(32)))
    key.chmod(0o600)
    (tmp_path / "k.key").write_bytes(bytes(range(32)))
    (tmp_path / "k.key").chmod(0o600)
    ok = tmp_path / "m" / "ok.yaml"
    ok.write_text(VALID + "connection:\n  signing: {key_file: k.key}\n")
    assert load_mission(ok).autopilot_signing is not None
    up = tmp_path / "m" / "up.yaml"
    up.write_text(VALID + "connection:\n  signing: {key_file: ../k.key}\n")
    with pytest.raises(MissionError) as exc:
        load_mission(up)
    _assert_located(exc.value.problems, str(up), 7, "connection.signing.key_file",
                    "may not leave the mission file's directory")


def test_check_process_refuses_with_exit_2(big_file: Path) -> None:
    """The real ``stt-offboard check`` process: exit 2, nothing on stdout, the located message
    on stderr (the 50 MB file, the bomb, a python tag, bad bytes, a core-checked failure)."""
    cases = [(big_file, (1, "(top level)", "file too large"))]
    cases += [(CORPUS / f"{n}.yaml", _expectation(CORPUS / f"{n}.yaml")) for n in VIA_CHECK]
    procs = [(p, e, subprocess.Popen([*_check_cmd(), "check", str(p)], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)) for p, e in cases]
    for path, (line, key, fragment), proc in procs:
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 2 and out == "", (path, out, err)
        _assert_located(err.splitlines(), str(path), line, key, fragment)


def test_check_process_imports_no_kernels_and_agrees_with_the_numba_path() -> None:
    """Why ``check`` is fast, without timing it: the check process imports neither numba nor
    asyncio nor the runtime, and (on the numpy reference path it uses) gives every example and
    corpus file the same verdict, word for word, as this process's loader (numba)."""
    paths = [str(p) for p in (*sorted(MISSIONS.glob("*.yaml")), *FILES)]
    code = (
        "import json, sys\n"
        "from stt_offboard.cli import main\n"
        "paths = sys.argv[2:]\n"
        "sys.argv = ['stt-offboard', 'check', '-q', sys.argv[1]]\n"
        "rc = main()\n"
        "heavy = sorted(m for m in ('numba', 'asyncio', 'scipy', 'stt_offboard.runtime',\n"
        "               'stt_offboard.fake_px4', 'stt_offboard.link') if m in sys.modules)\n"
        "from stt_offboard.mission.loader import MissionError, load_mission\n"
        "out = {}\n"
        "for p in paths:\n"
        "    try:\n"
        "        out[p] = load_mission(p).summary()\n"
        "    except MissionError as e:\n"
        "        out[p] = list(e.problems)\n"
        "print(json.dumps({'rc': rc, 'heavy': heavy, 'out': out}))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "STT_OFFBOARD_NO_NUMBA"}
    res = subprocess.run([sys.executable, "-c", code, str(MISSIONS / "paper_3d.yaml"), *paths],
                         capture_output=True, text=True, timeout=180, env=env)
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout.splitlines()[-1])
    assert got["rc"] == 0 and got["heavy"] == []
    for p in paths:
        try:
            mine: object = load_mission(p).summary()
        except MissionError as e:
            mine = list(e.problems)
        assert got["out"][p] == mine, p


def _listener() -> tuple[socket.socket, str]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.3)
    return s, f"udpout:127.0.0.1:{s.getsockname()[1]}"


def _arrived(s: socket.socket, wait_s: float = 0.3) -> list[tuple[bytes, object]]:
    """Every datagram waiting on ``s``, with its sender (then ``wait_s`` of quiet; on loopback
    a datagram sent before the sender returned is already queued, so 0 is enough then)."""
    got: list[tuple[bytes, object]] = []
    s.settimeout(wait_s)
    while True:
        try:
            got.append(s.recvfrom(65536))
        except (TimeoutError, BlockingIOError):
            return got


def test_fly_with_a_bad_mission_never_connects(tmp_path: Path) -> None:
    """``stt-offboard fly BAD.yaml`` where BAD's connection points at a socket we listen on:
    every part of the file but one assumption is fine, and not one datagram arrives; exit 2."""
    sock, address = _listener()
    with sock:
        bad = tmp_path / "bad.yaml"
        text = (CORPUS / "target_inside_obstacle.yaml").read_text()
        bad.write_text(text + f"connection: {{address: '{address}', connect_timeout_s: 2}}\n")
        res = subprocess.run([*_check_cmd(), "fly", str(bad), "--log-dir", str(tmp_path)],
                             capture_output=True, text=True, timeout=120)
        assert res.returncode == 2, res.stderr
        assert f"{bad}:5: legs[0].target.centre_m: target not clear" in res.stderr
        assert _arrived(sock) == []
        assert not any(tmp_path.glob("*/ticks.csv"))  # no flight log either


def test_fly_entry_point_refuses_every_corpus_file_without_a_datagram(tmp_path: Path) -> None:
    """The same in-process, for the whole corpus: ``fly FILE --connect`` at our socket (so even
    a bug could only talk to 127.0.0.1) exits 2 before the link exists."""
    from stt_offboard.runtime import cli as runtime_cli

    p = argparse.ArgumentParser(prog="stt-offboard")
    runtime_cli.register(p.add_subparsers(dest="command", required=True))
    sock, address = _listener()
    with sock:
        for path in FILES:
            with pytest.raises(MissionError):  # never start a real flight on a valid file
                load_mission(path)
            args = p.parse_args(["fly", str(path), "--connect", address,
                                 "--log-dir", str(tmp_path)])
            with pytest.raises(SystemExit) as exc:
                args.func(args)
            assert exc.value.code == 2, path.name
            assert _arrived(sock, 0.0) == [], path.name
        assert _arrived(sock) == []
