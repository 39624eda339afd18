"""The compiled tube is split over layer modules (tube_layout → tube_geometry → tube_obstacles
→ tube_dynamics → tube_certificate → tube_kernel); numba's disk cache keys each kernel on its
own file only, although the cached code has its callees compiled in. These tests pin the
shared stamp (tube_layout.share_cache_stamp) that makes an edit of any layer recompile every
tube kernel: without it an edit of, say, tube_certificate.py would leave tube_step's cached
code running the old rule (and a planted bug there would pass for killed or survived by
accident).
"""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

import pytest

from stt_offboard.core import (
    tube_certificate,
    tube_dynamics,
    tube_geometry,
    tube_kernel,
    tube_layout,
    tube_obstacles,
)
from stt_offboard.core._jit import HAVE_NUMBA

CORE_DIR = Path(tube_layout.__file__).resolve().parent
MODULES = (tube_layout, tube_geometry, tube_obstacles, tube_dynamics, tube_certificate,
           tube_kernel)


def _defines_kernels(path: Path) -> bool:
    """A top-level function decorated ``@kernel`` in the file."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return any(isinstance(n, ast.FunctionDef)
               and any(isinstance(d, ast.Name) and d.id == "kernel" for d in n.decorator_list)
               for n in tree.body)


def test_every_tube_kernel_file_is_in_the_stamp() -> None:
    """A new tube_*.py with kernels must join KERNEL_FILES (else its callers go stale)."""
    with_kernels = {p.name for p in CORE_DIR.glob("tube_*.py") if _defines_kernels(p)}
    assert with_kernels <= set(tube_layout.KERNEL_FILES), with_kernels
    assert {Path(m.__file__).name for m in MODULES} == set(tube_layout.KERNEL_FILES)


def test_an_edit_of_any_layer_changes_the_stamp(tmp_path: Path) -> None:
    for name in tube_layout.KERNEL_FILES:
        shutil.copy(CORE_DIR / name, tmp_path / name)
    base = tube_layout.layer_stamp(tmp_path)
    assert base == tube_layout.layer_stamp(CORE_DIR) == tube_layout.layer_stamp()
    for name in tube_layout.KERNEL_FILES:
        path = tmp_path / name
        text = path.read_text(encoding="utf-8")
        path.write_text(text + "\n# edited\n", encoding="utf-8")
        assert tube_layout.layer_stamp(tmp_path) != base, name
        path.write_text(text, encoding="utf-8")
    assert tube_layout.layer_stamp(tmp_path) == base


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not available")
def test_every_tube_kernel_carries_the_shared_stamp() -> None:
    stamp = tube_layout.layer_stamp()
    seen = 0
    for module in MODULES:
        for name, obj in vars(module).items():
            cache = getattr(obj, "_cache", None)
            if cache is None or getattr(obj, "__module__", None) != module.__name__:
                continue
            assert cache._cache_file._source_stamp == stamp, f"{module.__name__}.{name}"
            seen += 1
    # the entry points and the layers' helpers (not a vacuous pass)
    assert seen >= 40, seen
    assert tube_kernel.tube_step._cache._cache_file._source_stamp == stamp


class _FakeDispatcher:
    """What share_cache_stamp looks at on a numba dispatcher (py_func, __module__, _cache)."""

    def __init__(self, module: str, cache: object) -> None:
        self.py_func = lambda: None
        self.__module__ = module
        self._cache = cache


def test_without_the_stamp_attribute_the_disk_cache_is_switched_off(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A numba whose cache has no ``_cache_file._source_stamp``: the kernel gets no disk cache
    (never loads stale code), with one warning however many kernels; where the attribute
    is there it is stamped; plain functions and uncached dispatchers are left alone."""
    monkeypatch.setattr(tube_layout, "_WARNED", False)

    class CacheFile:
        _source_stamp = (1.0, 2)

    class Cache:
        def __init__(self, cache_file: object) -> None:
            self._cache_file = cache_file

    class NullCache:
        pass

    null = NullCache()
    ns = {"__name__": "m", "old1": _FakeDispatcher("m", Cache(object())),
          "old2": _FakeDispatcher("m", object()), "new": _FakeDispatcher("m", Cache(CacheFile())),
          "uncached": _FakeDispatcher("m", null), "elsewhere": _FakeDispatcher("x", object()),
          "plain": lambda: None}
    stamp = ("s", b"x")
    with pytest.warns(RuntimeWarning, match="not cached on disk") as seen:
        assert tube_layout.share_cache_stamp(ns, stamp) == 1
    assert len(seen) == 1
    for name in ("old1", "old2"):
        cache = ns[name]._cache  # type: ignore[attr-defined]
        assert isinstance(cache, tube_layout._NoDiskCache), name
        assert cache.load_overload(None, None) is None
    assert ns["new"]._cache._cache_file._source_stamp == stamp  # type: ignore[attr-defined]
    assert ns["uncached"]._cache is null  # type: ignore[attr-defined]
    assert not isinstance(ns["elsewhere"]._cache, tube_layout._NoDiskCache)  # type: ignore[attr-defined]


_CALLEE = "import numba\n\n\n@numba.njit(cache=True)\ndef f():\n    return {value}\n"
_CALLER = """import hashlib
import pathlib

import numba

from {callee} import f


@numba.njit(cache=True)
def g():
    return f()


if {shared}:
    from stt_offboard.core.tube_layout import share_cache_stamp

    _here = pathlib.Path(__file__).parent
    _h = hashlib.sha256(b"".join((_here / n).read_bytes() for n in ("{callee}.py", "{caller}.py")))
    share_cache_stamp(globals(), ("test", _h.digest()))
"""


def _fresh_g(directory: Path, callee: str, caller: str) -> int:
    """g() from a fresh import of the caller (its cached code, if the cache is fresh)."""
    import importlib
    import sys

    for name in (callee, caller):
        sys.modules.pop(name, None)
    sys.path.insert(0, str(directory))
    try:
        return int(importlib.import_module(caller).g())
    finally:
        sys.path.remove(str(directory))
        for name in (callee, caller):
            sys.modules.pop(name, None)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not available")
@pytest.mark.parametrize("shared", [False, True])
def test_an_edit_of_a_callee_file_reaches_the_cached_caller(tmp_path: Path, shared: bool) -> None:
    """End to end on numba's real disk cache: caller g (its own file) calls f (another file).
    Without the shared stamp the edited f is not seen (g's cache is keyed on g's file:
    stale, the reason for the stamp, and proof that this test can fail); with it, it is."""
    callee, caller = f"stamp_callee_{int(shared)}", f"stamp_caller_{int(shared)}"
    (tmp_path / f"{callee}.py").write_text(_CALLEE.format(value=1), encoding="utf-8")
    (tmp_path / f"{caller}.py").write_text(
        _CALLER.format(callee=callee, caller=caller, shared=shared), encoding="utf-8")
    assert _fresh_g(tmp_path, callee, caller) == 1  # compiled and saved
    (tmp_path / f"{callee}.py").write_text(_CALLEE.format(value="2 + 0"), encoding="utf-8")
    assert _fresh_g(tmp_path, callee, caller) == (2 if shared else 1)
