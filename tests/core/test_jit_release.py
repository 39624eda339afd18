"""core/_jit.release_link_ir: the entry kernels give up the LLVM IR numba keeps for linking
them into later callers (~10 % of the ``fly`` process's memory), which is safe only while no
kernel calls an entry kernel. Checked here: that rule over the source (and that the check can
fail), that warm-up really frees the IR, that an unlocked dispatcher is refused, and that the
kernels still fly the recorded golden scenes bit for bit afterwards."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

from stt_offboard.core import _jit
from stt_offboard.core._jit import ENTRY_KERNELS, HAVE_NUMBA

CORE = Path(_jit.__file__).resolve().parent
ENTRY_NAMES = frozenset(n for names in ENTRY_KERNELS.values() for n in names)


def _is_kernel(fn: ast.FunctionDef) -> bool:
    return any(isinstance(d, ast.Name) and d.id == "kernel" for d in fn.decorator_list)


def kernel_calls_to_entries(source: str) -> list[tuple[str, str]]:
    """(kernel, entry) for every call of an entry kernel inside a ``@kernel`` function."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef) and _is_kernel(node):
            for call in ast.walk(node):
                if isinstance(call, ast.Call):
                    f = call.func
                    name = f.id if isinstance(f, ast.Name) else (
                        f.attr if isinstance(f, ast.Attribute) else None)
                    if name in ENTRY_NAMES:
                        found.append((node.name, name))
    return found


def test_no_kernel_calls_an_entry_kernel() -> None:
    files = [*sorted(CORE.glob("*.py")), CORE.parent / "link" / "codec.py"]
    calls = {p.name: kernel_calls_to_entries(p.read_text()) for p in files}
    assert {k: v for k, v in calls.items() if v} == {}


def test_the_entry_names_exist_and_are_kernels() -> None:
    for module, names in ENTRY_KERNELS.items():
        tree = ast.parse(Path(importlib.import_module(module).__file__ or "").read_text())
        kernels = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)
                   and _is_kernel(n)}
        assert set(names) <= kernels, (module, set(names) - kernels)


def test_the_check_sees_a_kernel_that_calls_an_entry() -> None:
    planted = (
        "@kernel\n"
        "def helper(a):\n"
        "    return tube_kernel.tube_rollouts(a) + _guard_kernel(a)\n"
        "def plain(a):\n"
        "    return tube_sample(a)\n"  # Python may call an entry: not a link
    )
    assert kernel_calls_to_entries(planted) == [("helper", "tube_rollouts"),
                                                ("helper", "_guard_kernel")]


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed: no IR to release")
def test_warm_up_frees_the_link_ir_of_every_entry() -> None:
    from stt_offboard.core.flight_stack import warm_up
    from stt_offboard.link.codec import warm_up_batch_kernel

    warm_up()
    warm_up_batch_kernel()  # the app warms both (App._warm_up)
    for module, names in ENTRY_KERNELS.items():
        mod = importlib.import_module(module)
        for name in names:
            d = getattr(mod, name)
            assert d.overloads, (module, name)
            assert not d._can_compile, (module, name)  # locked before it was released
            for cres in d.overloads.values():
                assert cres.library._shared_module is None, (module, name)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
def test_an_unlocked_dispatcher_is_refused_and_a_locked_one_still_runs() -> None:
    import numba

    @numba.njit
    def add_one(x: float) -> float:
        return x + 1.0

    assert add_one(1.0) == 2.0
    with pytest.raises(ValueError, match="not locked"):
        _jit.release_link_ir(add_one)
    add_one.disable_compile()
    assert _jit.release_link_ir(add_one) >= 0
    assert add_one(2.0) == 3.0


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
def test_released_kernels_fly_a_golden_scene_bit_for_bit() -> None:
    from stt_offboard.core.flight_stack import warm_up
    from tests.core import test_golden as tg

    warm_up()  # funnel and guard released too (the tube releases at its first load)
    name = "paper_3d_closed_loop"
    assert tg.differences(name, tg._recorded(name), tg._today(name)) == []
