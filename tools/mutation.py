#!/usr/bin/env python3
"""Mutation-testing job (mutmut 3) over the pure-Python safety rules: do the tests notice?

    python3 tools/mutation.py [--only supervisor|link|fake_px4 ...] [--max-children N]
                              [--ignore TEST_PATH ...] [--json] [--keep] [--no-diffs]

Needs the ``mutation`` extra (``pip install -e ".[mutation]"``). Not part of CI (a few
minutes per target on 2 cores). Where ``tools/planted_bugs.py`` plants hand-written bugs (also
in the numba kernels, which this tool cannot reach: every kernel mutant would recompile for
about a minute), this one lets mutmut generate every small mutant (operator, constant,
comparison, argument, return value ...) of the named functions, see ``TARGETS``.

It copies the repository to a temporary directory (never touching the checkout it runs from),
writes the mutmut configuration there (``setup.cfg``: which file to mutate, which fast pure
tests guard it), runs ``mutmut run PATTERN ...`` for each target in the copy (mutmut makes its
own ``mutants/`` copy inside it and runs only the tests that cover each mutated function, with
``-x`` and a CPU-time limit) and prints per target

* killed    - a test failed (or the mutant hung past mutmut's limit: ``timeout``);
* survived  - every covering test passed: a gap, or an equivalent mutant (``EQUIVALENT``
              lists those with the reason they cannot change behaviour);
* no tests  - no selected test even runs the function.

and the diff of every survivor that is not listed as equivalent. Deterministic: mutmut's
mutants are a function of the source, the tests are seeded and run on virtual time.
Exit status 0 when no unexplained mutant survived, else 1.

mutmut 3 mutates inside functions and methods only: module-level tables (the supervisor's
``TRANSITIONS``, ``ACTION_MODES``, ``ESCALATION``, ``_TRIGGERS``) are out of its reach; the
tests that pin them are named in docs/testing.md.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import tokenize
from dataclasses import dataclass
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from tools.planted_bugs import (  # the one repo copier and SIGTERM exit
    _check_copy_imports,
    _copy_repo,
    _exit_on_sigterm,
)

TIMEOUT_S = 3600.0  # a whole target; mutmut itself limits each mutant's CPU time


@dataclass(frozen=True)
class Target:
    name: str
    path: str  # the file mutmut mutates
    functions: tuple[str, ...]  # mutmut name patterns (fnmatch) of the functions to mutate
    tests: tuple[str, ...]  # the fast, pure tests that guard them


_SUP = "stt_offboard.supervisor.supervisor.xǁSupervisorǁ"
_CMD = "stt_offboard.link.commands."
_PROTO = "stt_offboard.link.protocol.xǁMavlinkSessionǁ"
_FAKE = "stt_offboard.fake_px4.autopilot.xǁFakePx4ǁ"

TARGETS: tuple[Target, ...] = (
    Target(
        "supervisor", "stt_offboard/supervisor/supervisor.py",
        # every decision, trigger, escalation and the module's helpers
        ("stt_offboard.supervisor.supervisor.*",),
        # the hypothesis property tests (test_supervisor_properties.py, ~30 s) are left out:
        # every surviving mutant would run them in full
        ("tests/supervisor/test_supervisor_flow.py", "tests/supervisor/test_supervisor_triggers.py",
         "tests/supervisor/test_pose_frozen.py", "tests/supervisor/test_supervisor_mutants.py",
         "tests/supervisor/test_supervisor_mutants_2.py"),
    ),
    Target(
        "link_commands", "stt_offboard/link/commands.py",
        # the COMMAND_ACK / HEARTBEAT-confirmation state machine (not the PARAM manager)
        (f"{_CMD}xǁCommandManagerǁ*", f"{_CMD}x__result__mutmut_*",
         f"{_CMD}xǁCommandConfigǁ*", f"{_CMD}xǁCommandRequestǁ*"),
        ("tests/link/test_commands.py", "tests/link/test_ack_target_filter.py",
         "tests/link/test_protocol.py", "tests/link/test_commands_mutants.py",
         "tests/link/test_commands_mutants_2.py"),
    ),
    Target(
        "link_ack_filter", "stt_offboard/link/protocol.py",
        # where a received COMMAND_ACK / HEARTBEAT is matched and commands are written
        (f"{_PROTO}_on_command_ack*", f"{_PROTO}_write_commands*", f"{_PROTO}command_long*"),
        ("tests/link/test_commands.py", "tests/link/test_ack_target_filter.py",
         "tests/link/test_protocol.py", "tests/link/test_commands_mutants.py",
         "tests/link/test_commands_mutants_2.py"),
    ),
    Target(
        "fake_px4_failsafe", "stt_offboard/fake_px4/autopilot.py",
        # offboard-loss detection (COM_OF_LOSS_T), delay, COM_OBL_RC_ACT fallback, mode change
        (f"{_FAKE}_offboard_loss_fallback*", f"{_FAKE}_resolve_nav_mode*",
         f"{_FAKE}offboard_available*"),
        ("tests/fake_px4/test_offboard_loss_actions.py", "tests/fake_px4/test_autopilot.py",
         "tests/fake_px4/test_faults.py", "tests/fake_px4/test_fake_failsafe_mutants.py",
         "tests/fake_px4/test_fake_failsafe_mutants_2.py"),
    ),
)

# Survivors that cannot change behaviour (mutant name → why). Reviewed by hand; a mutant
# listed here that stops surviving is reported, so the list cannot go stale silently.
EQUIVALENT: dict[str, str] = {
    f"{_SUP}on_command_result__mutmut_51": "_offboard_failed = True → None: _offboard_refused "
    "resets it at once (retry) or leaves OFFBOARD_ENTRY (failsafe), so it is never read",
    f"{_SUP}on_command_result__mutmut_52": "_offboard_failed = True → False, as _51",
    f"{_SUP}_enter_offboard_entry__mutmut_10": "attempts reset 0 → 1: overwritten with 1 when "
    "the first DO_SET_MODE is sent, and read only after that",
    f"{_SUP}_check_disarmed__mutmut_4": "(heartbeat_t_s or 0.0) → 1.0: only read with the link "
    "up, which needs a fresh HEARTBEAT, so heartbeat_t_s is never None there",
    f"{_SUP}_close__mutmut_80": "(heartbeat_t_s or 0.0) → 1.0 after the link-up check, as "
    "_check_disarmed_4",
    f"{_SUP}_escalate__mutmut_2": "an assertion weakened (and → or): it holds on every path",
    # __init__ placeholders (each also declares the attribute's type): set again on entering
    # the phase that reads them, before any read (docs/testing.md, "Equivalent mutants")
    f"{_SUP}__init____mutmut_15": "_last_tel TelemetryState() → None: step() sets it first; "
    "only _go / _finish read it, and on_command_result reaches those after steps",
    f"{_SUP}__init____mutmut_16": "_waiting None → '': any non-tuple start differs from the "
    "first failing tuple, its only comparison",
    f"{_SUP}__init____mutmut_17": "_battery_warned False → None: read only as a truth value",
    f"{_SUP}__init____mutmut_19": "_params_warned False → None: read only as a truth value",
    f"{_SUP}__init____mutmut_22": "_arm_sent_t_s 0.0 → 1.0: set when arm is sent (PREFLIGHT → "
    "ARMING), read only in ARMING and the FLYING triggers",
    f"{_SUP}__init____mutmut_23": "_z_ground_m None → '': set at ARMING → TAKEOFF, read only "
    "in TAKEOFF",
    f"{_SUP}__init____mutmut_26": "_mode_at_arm None → '': set at ARMING → TAKEOFF, read only "
    "in TAKEOFF",
    f"{_SUP}__init____mutmut_27": "_takeoff_seen False → None: reset at ARMING → TAKEOFF, read "
    "only in TAKEOFF",
    f"{_SUP}__init____mutmut_28": "_takeoff_seen False → True: as _27",
    f"{_SUP}__init____mutmut_29": "_stream_t_s 0.0 → None: set on entering OFFBOARD_ENTRY "
    "(_enter_offboard_entry), read only there",
    f"{_SUP}__init____mutmut_30": "_stream_t_s 0.0 → 1.0: as _29",
    f"{_SUP}__init____mutmut_32": "_offboard_attempts 0 → None: reset on entering "
    "OFFBOARD_ENTRY, read only there",
    f"{_SUP}__init____mutmut_33": "_offboard_attempts 0 → 1: as _32",
    f"{_SUP}__init____mutmut_34": "_offboard_failed False → None: as _32",
    f"{_SUP}__init____mutmut_35": "_offboard_failed False → True: as _32",
    f"{_SUP}__init____mutmut_36": "_scheduled_start_s 0.0 → None: set when OFFBOARD is "
    "confirmed, before the first _late_by",
    f"{_SUP}__init____mutmut_37": "_scheduled_start_s 0.0 → 1.0: as _36",
    f"{_SUP}__init____mutmut_39": "_closing None → '': set on entering LANDING / FAILSAFE; "
    "on_command_result tests the state before it",
    f"{_SUP}_arming__mutmut_24": "_ekf_baseline = None at arming: _go sets it again on "
    "entering OFFBOARD_ENTRY, and estimator_reset is checked in STREAMING states only",
    f"{_SUP}_arming__mutmut_26": "_takeoff_seen False → None: read only as a truth value",
    f"{_SUP}_takeoff__mutmut_4": "at_alt False → None: read only as a truth value",
    f"{_SUP}_action_for__mutmut_3": "'disarmed' renamed: _trigger finishes a disarmed failsafe "
    "before it would ask _action_for",
    f"{_SUP}_action_for__mutmut_4": "as _3",
    f"{_SUP}_after_last_leg__mutmut_16": "_Closing(action=None): it runs in FLYING handlers "
    "only, after link_loss passed, so the link is up and _command_closing sets the action",
    f"{_SUP}_offboard_entry__mutmut_15": "_after_last_leg(None) for a mission without legs: "
    "Mission.legs has min_length=1 (and preflight refuses an empty one)",
    f"{_SUP}_enter_failsafe__mutmut_27": "name == 'link_loss' or not link_up → and: every "
    "caller passes link_up False for link_loss (_trigger) and True otherwise (a later "
    "trigger or handler runs only with the link up; on_command_result passes True)",
    f"{_SUP}_enter_failsafe__mutmut_29": "'link_loss' renamed there: as _27",
    f"{_SUP}_enter_failsafe__mutmut_30": "as _29",
    f"{_SUP}_trigger__mutmut_36": "name != 'link_loss' and _link_up → or: link_loss fired "
    "means the link is down; any other fired trigger means it is up (pilot_takeover needs "
    "it, the rest come after link_loss in TRIGGER_ORDER)",
    f"{_SUP}_trigger__mutmut_38": "'link_loss' renamed there: as _36",
    f"{_SUP}_trigger__mutmut_39": "as _38",
    f"{_SUP}_go__mutmut_5": "EKF baseline reset on more transitions: in STREAMING a new reset "
    "fires estimator_reset on the tick it shows, before a handler can make a transition, so "
    "the baseline already equals the count",
    f"{_SUP}_close__mutmut_56": "out = instead of += at the link-lost exit: the link-lost "
    "notice is on the first down tick, where now − since = 0 ≤ link_lost_exit_s (≥ 0 in "
    "every config; SupervisorConfig does not refuse a negative one)",
    f"{_SUP}_close__mutmut_68": "link_down_noted False → None on link back: a truth value",
    f"{_SUP}_close__mutmut_70": "link_down_since_s None → '' on link back: read only with the "
    "link down, after the first down tick set it again",
    f"{_SUP}_close__mutmut_163": "out = instead of += before escalating: out is empty there "
    "(a link-back tick re-commands and returns; a pilot or a confirmation returns first)",
    f"{_SUP}_command_closing__mutmut_4": "_Closing.attempts − 1: the field is never read",
    f"{_SUP}_command_closing__mutmut_5": "_Closing.attempts + 2: as _4",
    f"{_SUP}_command_closing__mutmut_7": "cast(None, action): typing.cast does nothing at run "
    "time",
    f"{_PROTO}_write_commands__mutmut_7": "(0, 0) → (1, 0) when there is nothing to send: "
    "the loop that would use the target ids does not run",
    f"{_PROTO}_write_commands__mutmut_8": "(0, 0) → (0, 1), as _7",
    f"{_CMD}xǁCommandManagerǁ_send__mutmut_15": "min(attempts, 255) → 256: a frame is sent "
    "with attempts ≤ tries − 1 ≤ 254 (CommandConfig bounds tries to 1..255), never clipped",
    f"{_CMD}xǁCommandManagerǁ_quiet__mutmut_6": "now + 1e-9 >= until → >: differs only when "
    "now is exactly until − 1e-9 (the tolerance exists so that 'at the deadline' counts)",
    f"{_CMD}xǁCommandManagerǁpoll__mutmut_15": "now + 1e-9 < deadline → <=: as _quiet_6",
    f"{_FAKE}_offboard_loss_fallback__mutmut_6": "the .get default (POSCTL → None) is "
    "unreachable: params.py refuses COM_OBL_RC_ACT outside 0..7 (test_offboard_loss_actions)",
    f"{_FAKE}_offboard_loss_fallback__mutmut_8": "the .get default dropped: unreachable, as _6",
    f"{_FAKE}_offboard_loss_fallback__mutmut_9": "key 0 → 1 (a duplicate key): 0 then falls "
    "to the default, which is POSCTL too",
}

_STATUS = ("killed", "timeout", "survived", "no tests", "suspicious", "skipped",
           "caught by type check", "not checked", "segfault", "check was interrupted by user")


def _write_config(repo: Path, target: Target, ignore: list[str]) -> list[str]:
    tests = [t for t in target.tests
             if (repo / t).exists() and not any(t == i or t.startswith(i.rstrip("/") + "/")
                                                 for i in ignore)]
    lines = "\n    ".join
    (repo / "setup.cfg").write_text(
        "[mutmut]\n"
        "source_paths = stt_offboard\n"
        f"only_mutate = {target.path}\n"
        f"pytest_add_cli_args_test_selection =\n    {lines(tests)}\n"
        "pytest_add_cli_args =\n    -p\n    no:cacheprovider\n    -m\n    not slow\n"
        "    -p\n    no:xdist\n"
        # a hung mutant (an endless loop) is killed after 15x the covering tests' time
        "timeout_multiplier = 15.0\n"
        "use_git_change_detection = false\n",
        encoding="utf-8")
    return tests


def _mutmut(repo: Path, args: list[str], timeout_s: float = TIMEOUT_S) -> tuple[int, str]:
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    env.pop("PYTHONPATH", None)
    # its own session, so a timeout or our SIGTERM also ends mutmut's forked workers
    p = subprocess.Popen([sys.executable, "-m", "mutmut", *args], cwd=repo, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         start_new_session=True)
    try:
        out, _ = p.communicate(timeout=timeout_s)
    except BaseException as e:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
        if isinstance(e, subprocess.TimeoutExpired):
            return -1, "timeout"
        raise
    return p.returncode, out


_RESULT = re.compile(r"^\s+(\S+): (.+)$")


def _results(repo: Path) -> dict[str, str]:
    _rc, out = _mutmut(repo, ["results", "--all", "true"], 600.0)
    found = {}
    for ln in out.splitlines():
        m = _RESULT.match(ln)
        if m and m.group(2) in _STATUS:
            found[m.group(1)] = m.group(2)
    return found


_DIFFS = """
import json, sys
from mutmut.mutation.diff_apply import get_diff_for_mutant
path, names = json.loads(sys.stdin.read())
print(json.dumps({n: get_diff_for_mutant(n, path=path) for n in names}))
"""


def _diffs(repo: Path, path: str, names: list[str]) -> dict[str, str]:
    """Every mutant's diff in one process (``mutmut show`` costs a start-up per mutant)."""
    if not names:
        return {}
    r = subprocess.run([sys.executable, "-c", _DIFFS], cwd=repo, input=json.dumps([path, names]),
                       capture_output=True, text=True, timeout=600.0, check=True)
    return {k: str(v).strip() for k, v in json.loads(r.stdout).items()}


def _message_only(diff: str) -> bool:
    """The mutant changes one human-readable text (a literal with a space: a Notify /
    STATUSTEXT / exception message, wrapped in XX, re-cased or replaced by None) and nothing
    else. Those survivors are counted apart: the texts are not a safety rule."""
    minus = [ln[1:] for ln in diff.splitlines() if ln.startswith("-") and not ln.startswith("---")]
    plus = [ln[1:] for ln in diff.splitlines() if ln.startswith("+") and not ln.startswith("+++")]
    if len(minus) != 1 or len(plus) != 1:
        return False
    try:
        a = [t for t in tokenize.generate_tokens(io.StringIO(minus[0].strip()).readline)]
        b = [t for t in tokenize.generate_tokens(io.StringIO(plus[0].strip()).readline)]
    except (tokenize.TokenError, SyntaxError):
        return False
    if len(a) != len(b):
        return False
    changed = [(x, y) for x, y in zip(a, b, strict=True) if x.string != y.string]
    if len(changed) != 1:
        return False
    x, y = changed[0]
    return (x.type == tokenize.STRING and " " in x.string
            and (y.type == tokenize.STRING or y.string == "None"))


def _selected(name: str, target: Target) -> bool:
    from fnmatch import fnmatch
    return any(fnmatch(name, p) for p in target.functions)


def run_target(repo: Path, target: Target, ignore: list[str], max_children: int,
               diffs: bool) -> dict[str, object]:
    shutil.rmtree(repo / "mutants", ignore_errors=True)
    tests = _write_config(repo, target, ignore)
    t0 = time.monotonic()
    rc, out = _mutmut(repo, ["run", "--max-children", str(max_children), *target.functions])
    dur = time.monotonic() - t0
    res = {k: v for k, v in _results(repo).items() if _selected(k, target)}
    if not res:
        tail = "\n".join(out.splitlines()[-30:])
        return {"target": target.name, "status": "error", "seconds": round(dur, 1),
                "detail": f"mutmut run exit {rc}, no results:\n{tail}"}
    counts = {s: sum(v == s for v in res.values()) for s in sorted(set(res.values()))}
    survivors = sorted(k for k, v in res.items() if v == "survived")
    unexplained = [k for k in survivors if k not in EQUIVALENT]
    stale_equivalent = [k for k in EQUIVALENT if k in res and res[k] != "survived"]
    shown = _diffs(repo, target.path, unexplained)
    messages = sorted(k for k in unexplained if _message_only(shown[k]))
    unexplained = [k for k in unexplained if k not in messages]
    if not diffs:
        shown = {}
    shown = {k: d for k, d in shown.items() if k in unexplained}
    return {"target": target.name, "status": "ok", "seconds": round(dur, 1), "tests": tests,
            "mutants": len(res), "counts": counts, "survived": survivors,
            "equivalent": [k for k in survivors if k in EQUIVALENT], "message_only": messages,
            "unexplained": unexplained, "stale_equivalent": stale_equivalent, "diffs": shown}


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGTERM, _exit_on_sigterm)  # the finally block cleans the copy up
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    names = [t.name for t in TARGETS]
    ap.add_argument("--only", nargs="+", choices=names, metavar="TARGET",
                    help=f"run these targets only ({', '.join(names)})")
    ap.add_argument("--ignore", nargs="+", default=[], metavar="PATH",
                    help="leave these test files out (e.g. the new *_mutants.py: 'before' counts)")
    ap.add_argument("--max-children", type=int, default=2, help="parallel mutant workers")
    ap.add_argument("--json", action="store_true", help="print the rows as one JSON line")
    ap.add_argument("--keep", action="store_true", help="keep the temporary copy")
    ap.add_argument("--no-diffs", action="store_true", help="do not print survivors' diffs")
    args = ap.parse_args(argv)
    try:
        import mutmut  # noqa: F401
    except ImportError:
        ap.error('mutmut is not installed: pip install -e ".[mutation]"')
    targets = [t for t in TARGETS if not args.only or t.name in args.only]
    tmp = Path(tempfile.mkdtemp(prefix="mutation_"))
    rows: list[dict[str, object]] = []
    try:
        repo = _copy_repo(tmp)
        _check_copy_imports(repo)
        for t in targets:
            row = run_target(repo, t, args.ignore, args.max_children, not args.no_diffs)
            rows.append(row)
            if row["status"] != "ok":
                print(f"{t.name:18s} error  {row['seconds']:7.1f} s\n{row['detail']}", flush=True)
                continue
            counts = row["counts"]
            assert isinstance(counts, dict)
            print(f"{t.name:18s} {row['mutants']:4d} mutants {row['seconds']:7.1f} s  "
                  + ", ".join(f"{k} {v}" for k, v in counts.items())
                  + f"  (equivalent {len(row['equivalent'])},"  # type: ignore[arg-type]
                  f" message text {len(row['message_only'])},"  # type: ignore[arg-type]
                  f" unexplained {len(row['unexplained'])})", flush=True)  # type: ignore[arg-type]
            for k in row["stale_equivalent"]:  # type: ignore[attr-defined]
                print(f"  EQUIVALENT entry no longer survives: {k}")
            for k, d in row["diffs"].items():  # type: ignore[attr-defined]
                print(f"  SURVIVED {k}\n" + "\n".join("    " + ln for ln in d.splitlines()[1:]))
    finally:
        if args.keep:
            print(f"copy kept in {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    total = {"mutants": sum(int(r.get("mutants", 0)) for r in rows),  # type: ignore[call-overload]
             "survived": sum(len(r.get("survived", [])) for r in rows),  # type: ignore[arg-type]
             "unexplained": sum(len(r.get("unexplained", [])) for r in rows)}  # type: ignore[arg-type]
    print("mutation: " + ", ".join(f"{k} {v}" for k, v in total.items())
          + f" ({len(rows)} targets)")
    if args.json:
        print(json.dumps({"total": total, "targets": rows}, ensure_ascii=False))
    bad = any(r["status"] != "ok" or r["unexplained"] or r["stale_equivalent"] for r in rows)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
