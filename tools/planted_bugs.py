#!/usr/bin/env python3
"""Planted-bug (mutation) job for the safety-critical functions: do the tests notice?

    python3 tools/planted_bugs.py [--list] [--only NAME ...] [--ignore TEST_PATH ...]
                                  [--tests TEST_PATH ...] [--json] [--keep]

Each entry of BUGS is a small, deliberate bug in one safety rule (the tube certificate's
centre margin, the sub-step acceptance's swept gap, the collision guard's trigger, the
supervisor's trigger thresholds, the fake PX4's offboard-loss failsafe and its timing, the
link's COMMAND_ACK matching): one or more exact text edits (file, original text, mutated
text, how many times the original must occur) and the test files that guard that rule.
The job copies the repository once to a temporary directory (never touching the checkout
it runs from), then for each bug: applies its edits to the copy, runs
``python -m pytest -x -q -p no:cacheprovider <its tests>`` there (the copy's package first on
sys.path), restores the files (and their mtimes, so numba's on-disk cache stays valid), and
reports

* killed   - a test failed: the bug was caught;
* survived - every selected test passed: no test pins this rule;
* stale    - the original text is not in the file (or not the given number of times): the
             code moved on, update the entry;
* error    - pytest could not run (collection error, timeout): look at the output.

Each distinct test selection first runs once unmutated; tests that fail already (a file
someone is editing, a flaky test) are deselected for the mutants and listed, so a broken
baseline cannot pass for a kill.

Deterministic: the edits are fixed and the suite is seeded (hypothesis derandomized). Not
part of CI (minutes per bug: the kernels recompile in the copy). "Before" figures for new
tests: ``--ignore tests/core/test_swept_gap.py ...`` runs the same bugs without them.
Exit status 0 when no bug survived (and none is stale or errored), else 1.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TIMEOUT_S = 1800.0

TUBE_TESTS = (
    "tests/core/test_tube.py", "tests/core/test_tube_adversarial.py",
    "tests/core/test_tube_properties.py", "tests/core/test_tube_kernel.py",
    "tests/core/test_tube_equivalence.py", "tests/core/test_certificate_margin.py",
    "tests/core/test_swept_gap.py",
)
GUARD_TESTS = ("tests/core/test_guard.py", "tests/core/test_guard_boundaries.py",
               "tests/core/test_flight_stack.py")
SUPERVISOR_TESTS = ("tests/supervisor",)
# the certificate trigger's comparison (the same text is in _check_frozen: take its line before)
_CERT_RULE = ("since = self._cert_false_since_s\n"
              "        if since is not None and obs.now_s - since > thr")
FAKE_TESTS = (
    "tests/fake_px4/test_autopilot.py", "tests/fake_px4/test_faults.py",
    "tests/fake_px4/test_offboard_loss_actions.py",
)
LINK_TESTS = ("tests/link",)


@dataclass(frozen=True)
class Edit:
    path: str  # relative to the repository root
    original: str
    mutated: str
    count: int = 1  # exact number of occurrences of ``original`` (all are replaced)


@dataclass(frozen=True)
class PlantedBug:
    name: str
    why: str  # the safety rule it breaks
    edits: tuple[Edit, ...]
    tests: tuple[str, ...]
    extra_args: tuple[str, ...] = field(default=())


BUGS: tuple[PlantedBug, ...] = (
    PlantedBug(
        "certificate_margin_1mm",
        "centre margin ok with d̂ − ρ_min > −1 mm (Theorem 3.1's margin loosened), everywhere "
        "a certificate is built (tube.py's builders from the kernel's numbers, the T18 "
        "re-check, the reference)",
        (Edit("stt_offboard/core/tube.py", "s2(c, margin > 0.0)", "s2(c, margin > -1e-3)"),
         Edit("stt_offboard/core/flight_stack.py", "centre_margin_ok=margin > 0.0,",
              "centre_margin_ok=margin > -1e-3,"),
         Edit("tests/core/_tube_reference.py", "centre_margin_ok=margin > 0.0,",
              "centre_margin_ok=margin > -1e-3,")),
        (*TUBE_TESTS, "tests/core/test_flight_stack.py"),
    ),
    PlantedBug(
        "swept_gap_removed",
        "sub-step acceptance checks gaps at sub-step ends only (the kernel and the reference)",
        (Edit("stt_offboard/core/tube_certificate.py",
              "        if not closest - r_hi - rho_min > 0.0:",
              "        if not closest - r_hi - rho_min > -1e300:"),
         Edit("tests/core/_tube_reference.py", "return bool(_ALL((gaps_swept > 0.0) | not_worse))",
              "return bool(_ALL((gaps_swept > -1e300) | not_worse))")),
        TUBE_TESTS,
    ),
    PlantedBug(
        "tube_end_gap_strict",
        "a sub-step may end exactly on a margin (gap ≥ 0 instead of > 0 at the end)",
        (Edit("stt_offboard/core/tube_certificate.py",
              "    if c_dmin - rho_min <= 0.0:\n"
              "        for j in range(m):\n"
              "            ge = c_dhat[j] - rho_min\n"
              "            gs = g_dhat[j] - rho_min\n"
              "            if not (ge > 0.0 or (gs <= 0.0 and ge >= gs)):",
              "    if c_dmin - rho_min < 0.0:\n"
              "        for j in range(m):\n"
              "            ge = c_dhat[j] - rho_min\n"
              "            gs = g_dhat[j] - rho_min\n"
              "            if not (ge >= 0.0 or (gs <= 0.0 and ge >= gs)):"),
         Edit("tests/core/_tube_reference.py",
              "if cgeo[3] - rho_min <= 0.0 and not bool(_ALL((gaps_end > 0.0) | not_worse)):",
              "if cgeo[3] - rho_min < 0.0 and not bool(_ALL((gaps_end >= 0.0) | not_worse)):")),
        TUBE_TESTS,
    ),
    PlantedBug(
        "tube_clear_loosened",
        "Γ ∩ U = ∅ certified with ρ up to 1 mm over the nearest obstacle",
        (Edit("tests/core/_tube_reference.py", "tube_clear=rho <= dmin,",
              "tube_clear=rho <= dmin + 1e-3,"),
         Edit("stt_offboard/core/tube.py", "s0(c, rho <= dmin)", "s0(c, rho <= dmin + 1e-3)")),
        TUBE_TESTS,
    ),
    PlantedBug(
        "guard_trigger_doubled",
        "the collision guard (C7) acts only at twice its trigger fraction (order 2; the kernel and"
        " the oracle)",
        (Edit("stt_offboard/core/guard.py", "thr = c[_C_TRIGGER] * brake",
              "thr = 2.0 * c[_C_TRIGGER] * brake"),
         Edit("tests/core/_guard_reference.py",
              "idx = np.flatnonzero(need > self.p.trigger_fraction * brake)",
              "idx = np.flatnonzero(need > 2.0 * self.p.trigger_fraction * brake)")),
        GUARD_TESTS,
    ),
    PlantedBug(
        "guard_order1_slack",
        "the order-1 guard lets the closing speed exceed its cap by 0.05 m/s (the kernel and the "
        "oracle)",
        (Edit("stt_offboard/core/guard.py", "        if ex > 0.0:\n", "        if ex > 0.05:\n"),
         Edit("tests/core/_guard_reference.py", "idx = np.flatnonzero(excess > 0.0)",
              "idx = np.flatnonzero(excess > 0.05)")),
        GUARD_TESTS,
    ),
    PlantedBug(
        "supervisor_tube_exit_ge",
        "tube-exit trigger fires at exactly its threshold (> → ≥)",
        (Edit("stt_offboard/supervisor/supervisor.py", "obs.tick.tube_exit_m > thr",
              "obs.tick.tube_exit_m >= thr"),),
        SUPERVISOR_TESTS,
    ),
    PlantedBug(
        "supervisor_certificate_ge",
        "certificate trigger fires after exactly its threshold (> → ≥)",
        (Edit("stt_offboard/supervisor/supervisor.py", _CERT_RULE, _CERT_RULE.replace(
              "since > thr", "since >= thr")),),
        SUPERVISOR_TESTS,
    ),
    PlantedBug(
        "supervisor_certificate_late",
        "certificate trigger waits 0.1 s longer than configured",
        (Edit("stt_offboard/supervisor/supervisor.py", _CERT_RULE, _CERT_RULE.replace(
              "since > thr", "since > thr + 0.1")),),
        SUPERVISOR_TESTS,
    ),
    PlantedBug(
        "supervisor_obstacles_stale_ge",
        "stale-obstacle trigger at exactly its threshold (> → ≥)",
        (Edit("stt_offboard/supervisor/supervisor.py", "obs.obstacle_age_s > thr",
              "obs.obstacle_age_s >= thr"),),
        SUPERVISOR_TESTS,
    ),
    PlantedBug(
        "supervisor_overrun_gt",
        "loop-overrun trigger one overrun late (≥ → >)",
        (Edit("stt_offboard/supervisor/supervisor.py", "obs.loop_overruns_in_row >= thr",
              "obs.loop_overruns_in_row > thr"),),
        SUPERVISOR_TESTS,
    ),
    PlantedBug(
        "supervisor_battery_le",
        "battery trigger at exactly its threshold (< → ≤)",
        (Edit("stt_offboard/supervisor/supervisor.py", "pct is not None and pct < thr",
              "pct is not None and pct <= thr"),),
        SUPERVISOR_TESTS,
    ),
    PlantedBug(
        "supervisor_pose_age_ge",
        "stale-pose trigger on the tick's pose age at exactly its threshold (> → ≥)",
        (Edit("stt_offboard/supervisor/supervisor.py", "obs.tick.pose_age_s > thr",
              "obs.tick.pose_age_s >= thr"),),
        SUPERVISOR_TESTS,
    ),
    PlantedBug(
        "fake_offboard_loss_actions_1_2_3",
        "COM_OBL_RC_ACT 1/2/3 → the wrong fallback (Position, Altitude, Land)",
        (Edit("stt_offboard/fake_px4/autopilot.py",
              "0: pm.POSCTL, 1: pm.ALTCTL, 2: pm.STABILIZED, 3: pm.AUTO_RTL,",
              "0: pm.POSCTL, 1: pm.POSCTL, 2: pm.ALTCTL, 3: pm.AUTO_LAND,"),),
        FAKE_TESTS,
    ),
    PlantedBug(
        "fake_offboard_loss_actions_6_7",
        "COM_OBL_RC_ACT 6/7 (terminate/disarm) → Land / Hold",
        (Edit("stt_offboard/fake_px4/autopilot.py", "6: TERMINATION, 7: TERMINATION,",
              "6: pm.AUTO_LAND, 7: pm.AUTO_LOITER,"),),
        FAKE_TESTS,
    ),
    PlantedBug(
        "fake_failsafe_delay_doubled",
        "the fake's offboard-loss fallback comes one failsafe delay late",
        (Edit("stt_offboard/fake_px4/autopilot.py",
              "if self._now_s - self._offboard_unavailable_since_s >= self.cfg.failsafe_delay_s:",
              "if self._now_s - self._offboard_unavailable_since_s >= "
              "2.0 * self.cfg.failsafe_delay_s:"),),
        FAKE_TESTS,
    ),
    PlantedBug(
        "ack_target_component_ignored",
        "COMMAND_ACK for another component of our system resolves our command",
        (Edit("stt_offboard/link/protocol.py",
              "            tcomp not in (0, self.config.src_component)\n",
              "            False\n"),),
        LINK_TESTS,
    ),
    PlantedBug(
        "ack_armed_confirm_ignores_state",
        "ARM/DISARM confirmed by any HEARTBEAT, armed or not",
        (Edit("stt_offboard/link/commands.py",
              "isinstance(c, ConfirmArmed) and hb.armed == c.armed",
              "isinstance(c, ConfirmArmed)"),),
        LINK_TESTS,
    ),
)


_SKIP = shutil.ignore_patterns(".git", "__pycache__", ".mypy_cache", ".ruff_cache",
                               ".pytest_cache", ".hypothesis", "logs", "*.egg-info")


def _copy_repo(dest: Path) -> Path:
    repo = dest / "repo"
    shutil.copytree(ROOT, repo, ignore=_SKIP, symlinks=True)
    return repo


def _apply(repo: Path, bug: PlantedBug) -> tuple[dict[Path, tuple[str, os.stat_result]], str]:
    """Apply every edit; returns (saved originals, problem). A problem = stale: nothing is
    left applied."""
    saved: dict[Path, tuple[str, os.stat_result]] = {}
    texts: dict[Path, str] = {}
    for e in bug.edits:
        p = repo / e.path
        if not p.is_file():
            return {}, f"{e.path}: no such file"
        if p not in texts:
            texts[p] = p.read_text(encoding="utf-8")
            saved[p] = (texts[p], p.stat())
        n = texts[p].count(e.original)
        if n != e.count:
            return {}, f"{e.path}: {e.original!r} occurs {n} times, expected {e.count}"
        texts[p] = texts[p].replace(e.original, e.mutated)
    for p, text in texts.items():
        p.write_text(text, encoding="utf-8")
    return saved, ""


def _restore(saved: dict[Path, tuple[str, os.stat_result]]) -> None:
    for p, (text, st) in saved.items():
        p.write_text(text, encoding="utf-8")
        os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))


def _run_tests(repo: Path, tests: list[str], ignore: list[str], deselect: Sequence[str] = (),
               stop_first: bool = True) -> tuple[int, str, float]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(repo), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    cmd = [sys.executable, "-m", "pytest", *(["-x"] if stop_first else []), "-q", "-rfE",
           "-p", "no:cacheprovider", "-m", "not slow", *tests,
           *(f"--ignore={i}" for i in ignore), *(f"--deselect={d}" for d in deselect)]
    t0 = time.monotonic()
    try:
        r = subprocess.run(cmd, cwd=repo, env=env, capture_output=True, text=True,
                           timeout=TIMEOUT_S, check=False)
    except subprocess.TimeoutExpired:
        return -1, "timeout", time.monotonic() - t0
    return r.returncode, r.stdout + r.stderr, time.monotonic() - t0


def _ignored(path: str, ignore: list[str]) -> bool:
    p = Path(path)
    return any(p == Path(i) or Path(i) in p.parents for i in ignore)


def _failing_ids(out: str) -> list[str]:
    """Node ids of the FAILED / ERROR lines of a pytest -rfE summary."""
    ids = []
    for ln in out.splitlines():
        if ln.startswith(("FAILED ", "ERROR ")):
            ids.append(ln.split(" ", 2)[1])
    return ids


def _baseline(repo: Path, tests: list[str], ignore: list[str]) -> tuple[list[str], str]:
    """Run the unmutated selection once: tests failing already (e.g. a file someone is
    editing) are deselected for the mutants, so they cannot count as kills. Returns (ids,
    problem) with a problem when pytest itself could not run the selection."""
    rc, out, _ = _run_tests(repo, tests, ignore, stop_first=False)
    if rc in (0, 1):
        return _failing_ids(out), ""
    return [], (out.splitlines()[-1] if out else f"pytest exit status {rc}")


def _check_copy_imports(repo: Path) -> None:
    """The copy's package must win over the editable install of the checkout."""
    env = dict(os.environ, PYTHONPATH=str(repo))
    probe = "import stt_offboard; print(stt_offboard.__file__)"
    out = subprocess.run([sys.executable, "-c", probe], cwd=repo, env=env, capture_output=True,
                         text=True, check=True).stdout
    if not Path(out.strip()).resolve().is_relative_to(repo.resolve()):
        raise SystemExit(f"planted_bugs: the copy imports {out.strip()}, not its own package")


def run(bugs: list[PlantedBug], tests: list[str] | None, ignore: list[str], keep: bool,
        verbose: bool) -> list[dict[str, object]]:
    tmp = Path(tempfile.mkdtemp(prefix="planted_bugs_"))
    rows: list[dict[str, object]] = []
    try:
        repo = _copy_repo(tmp)
        _check_copy_imports(repo)
        baselines: dict[tuple[str, ...], tuple[list[str], str]] = {}
        for bug in bugs:
            # pytest collects an explicitly named file even when --ignore names it too
            sel = [t for t in (tests or list(bug.tests))
                   if (repo / t).exists() and not _ignored(t, ignore)]
            if tuple(sel) not in baselines:
                baselines[tuple(sel)] = base = _baseline(repo, sel, ignore)
                if base[0]:
                    print(f"baseline: deselected (already failing unmutated): {base[0]}",
                          flush=True)
            broken, base_problem = baselines[tuple(sel)]
            if base_problem:
                rows.append({"name": bug.name, "status": "error",
                             "detail": f"baseline: {base_problem}"})
                print(f"{bug.name:36s} error     baseline: {base_problem}", flush=True)
                continue
            saved, problem = _apply(repo, bug)
            if problem:
                rows.append({"name": bug.name, "status": "stale", "detail": problem})
                print(f"{bug.name:36s} stale     {problem}", flush=True)
                continue
            try:
                rc, out, dur = _run_tests(repo, sel, ignore, broken)
            finally:
                _restore(saved)
            status = {0: "survived", 1: "killed"}.get(rc, "error")
            failed = [ln for ln in out.splitlines() if ln.startswith(("FAILED", "ERROR"))]
            detail = failed[0] if failed else (out.splitlines()[-1] if out else "")
            rows.append({"name": bug.name, "status": status, "seconds": round(dur, 1),
                         "detail": detail, "why": bug.why})
            print(f"{bug.name:36s} {status:9s} {dur:6.1f} s  {detail}", flush=True)
            if verbose and status == "error":
                print(out)
    finally:
        if keep:
            print(f"copy kept in {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    return rows


def _exit_on_sigterm(signum: int, frame: object) -> None:
    raise SystemExit(143)


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGTERM, _exit_on_sigterm)  # the finally blocks clean the copy up
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--list", action="store_true", help="list the planted bugs and exit")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run these bugs only")
    ap.add_argument("--tests", nargs="+", metavar="PATH",
                    help="run these test paths for every bug instead of each bug's own")
    ap.add_argument("--ignore", nargs="+", default=[], metavar="PATH",
                    help="leave these test paths out (e.g. new tests, for a 'before' count)")
    ap.add_argument("--json", action="store_true", help="print the rows as one JSON line")
    ap.add_argument("--keep", action="store_true", help="keep the temporary copy")
    ap.add_argument("-v", "--verbose", action="store_true", help="show pytest output on errors")
    args = ap.parse_args(argv)
    by_name = {b.name: b for b in BUGS}
    if args.list:
        for b in BUGS:
            print(f"{b.name:36s} {b.why}")
        return 0
    unknown = [n for n in args.only or [] if n not in by_name]
    if unknown:
        ap.error(f"unknown bug name(s) {unknown}; --list shows them")
    bugs = [by_name[n] for n in args.only] if args.only else list(BUGS)
    rows = run(bugs, args.tests, args.ignore, args.keep, args.verbose)
    counts = {s: sum(r["status"] == s for r in rows)
              for s in ("killed", "survived", "stale", "error")}
    print("planted bugs: " + ", ".join(f"{k} {v}" for k, v in counts.items())
          + f" (of {len(rows)})")
    if args.json:
        print(json.dumps({"counts": counts, "bugs": rows}))
    return 0 if counts["survived"] == counts["stale"] == counts["error"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
