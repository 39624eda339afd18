"""Our MAVLink dialect (``dialects/stt.xml``), generated with pymavlink's mavgen on first use.

Why generate at run time: a checked-in generated module (~17k lines) drifts from the XML and
from the installed pymavlink; mavgen takes well under a second, so we generate once per
(XML, pymavlink) pair and cache the result.

Cache: ``$XDG_CACHE_HOME/stt_offboard/dialects/<key>/`` (default ``~/.cache/...``) where
``<key>`` is a SHA-256 over our XML, every XML it includes (taken from the installed pymavlink,
``pymavlink/dialects/v20``), the pymavlink version and ``_GENERATOR_REVISION``. Any change to any
of them makes a new directory; stale ones are never reused. ``STT_OFFBOARD_DIALECT_CACHE``
overrides the root (tests use it).

Concurrency: each process generates into its own ``mkdtemp`` directory next to the final one and
publishes it with one ``os.rename`` (atomic on POSIX). If another process won the race, rename
fails because the target exists, and we drop our copy and use theirs. A reader therefore only
ever sees a complete directory. If the cache root is not writable we generate into a private
temporary directory (removed at exit) and say so in a log warning.
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import importlib.util
import io
import logging
import os
import re
import shutil
import sys
import tempfile
import threading
import types
from pathlib import Path

__all__ = [
    "DIALECT_XML",
    "MSG_ID_OBSTACLE_DISTANCE_3D",
    "MSG_ID_STT_OBSTACLE",
    "DialectError",
    "cache_root",
    "load_dialect",
]

log = logging.getLogger(__name__)

DIALECT_XML = Path(__file__).resolve().parent / "dialects" / "stt.xml"
MSG_ID_STT_OBSTACLE = 59200
MSG_ID_OBSTACLE_DISTANCE_3D = 11037
_MODULE_NAME = "stt_offboard_mavlink_stt"
# Bump when the way we generate changes (options, file layout), to invalidate old caches.
_GENERATOR_REVISION = "1"
_INCLUDE_RE = re.compile(rb"<include>\s*([^<\s]+)\s*</include>")

_lock = threading.Lock()
_loaded: types.ModuleType | None = None


class DialectError(RuntimeError):
    """The dialect could not be generated or imported (names the file and the cause)."""


def _pymavlink_xml_dir() -> Path:
    import pymavlink

    return Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"


def _pymavlink_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("pymavlink")
    except PackageNotFoundError:  # pragma: no cover - vendored copy
        return "unknown"


def _xml_closure(root_xml: Path, include_dir: Path) -> dict[str, bytes]:
    """Our XML and every file it includes, transitively, by file name.

    Includes resolve first next to our XML, then in pymavlink's v20 dialect directory, which is
    where mavgen would find them if our XML lived there.
    """
    files: dict[str, bytes] = {}
    pending = [root_xml]
    while pending:
        path = pending.pop()
        if path.name in files:
            continue
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise DialectError(f"cannot read dialect XML {path}: {exc}") from exc
        files[path.name] = data
        for raw in _INCLUDE_RE.findall(data):
            name = raw.decode()
            local = root_xml.parent / name
            pending.append(local if local.exists() else include_dir / name)
    return files


def cache_root() -> Path:
    """Directory under which generated dialects are cached (see the module docstring)."""
    override = os.environ.get("STT_OFFBOARD_DIALECT_CACHE")
    if override:
        return Path(override)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "stt_offboard" / "dialects"


def _cache_key(files: dict[str, bytes]) -> str:
    h = hashlib.sha256()
    h.update(f"rev={_GENERATOR_REVISION};pymavlink={_pymavlink_version()};".encode())
    for name in sorted(files):
        h.update(name.encode() + b"\0" + hashlib.sha256(files[name]).digest())
    return h.hexdigest()[:32]


def _generate_into(build_dir: Path, root_name: str, files: dict[str, bytes]) -> None:
    """Run mavgen (Python, MAVLink 2) on copies of the XML set; writes ``build_dir/stt.py``."""
    from pymavlink.generator import mavgen, mavparse

    xml_dir = build_dir / "xml"
    xml_dir.mkdir()
    for name, data in files.items():
        (xml_dir / name).write_bytes(data)
    out_base = build_dir / "stt"  # mavgen_python writes <output>.py
    opts = mavgen.Opts(
        str(out_base), wire_protocol=mavparse.PROTOCOL_2_0, language="Python3", validate=False
    )
    chatter = io.StringIO()
    try:
        with contextlib.redirect_stdout(chatter):
            ok = mavgen.mavgen(opts, [str(xml_dir / root_name)])
    except Exception as exc:  # mavgen raises bare exceptions and calls exit() on some errors
        raise DialectError(f"mavgen failed on {DIALECT_XML}: {exc}\n{chatter.getvalue()}") from exc
    except SystemExit as exc:
        raise DialectError(f"mavgen exited on {DIALECT_XML}: {chatter.getvalue()}") from exc
    if not ok or not (build_dir / "stt.py").exists():
        raise DialectError(f"mavgen produced no module for {DIALECT_XML}:\n{chatter.getvalue()}")


def _ensure_generated(files: dict[str, bytes], root_name: str) -> Path:
    """Path of a complete generated ``stt.py``, generating it if needed (see module docstring)."""
    key = _cache_key(files)
    root = cache_root()
    final = root / key
    module = final / "stt.py"
    if module.exists():
        return module
    try:
        root.mkdir(parents=True, exist_ok=True)
        build = Path(tempfile.mkdtemp(prefix=f".{key}.", dir=root))
    except OSError as exc:
        tmp = Path(tempfile.mkdtemp(prefix="stt_offboard_dialect_"))
        atexit.register(shutil.rmtree, tmp, True)
        log.warning("dialect cache %s not writable (%s); generating into %s", root, exc, tmp)
        _generate_into(tmp, root_name, files)
        return tmp / "stt.py"
    try:
        _generate_into(build, root_name, files)
        try:
            os.rename(build, final)
        except OSError:
            if not module.exists():  # not a lost race: a real failure
                raise
    finally:
        shutil.rmtree(build, ignore_errors=True)  # no-op after a successful rename
    return module


def load_dialect() -> types.ModuleType:
    """The generated pymavlink module for ``dialects/stt.xml`` (common.xml + our messages).

    Cached per process after the first call; thread-safe.

    Raises:
        DialectError: the XML cannot be read, mavgen fails, or the module cannot be imported.
    """
    global _loaded
    with _lock:
        if _loaded is not None:
            return _loaded
        files = _xml_closure(DIALECT_XML, _pymavlink_xml_dir())
        path = _ensure_generated(files, DIALECT_XML.name)
        spec = importlib.util.spec_from_file_location(_MODULE_NAME, path)
        if spec is None or spec.loader is None:
            raise DialectError(f"cannot import generated dialect {path}")
        module = importlib.util.module_from_spec(spec)
        sys.modules[_MODULE_NAME] = module
        try:
            spec.loader.exec_module(module)
        except Exception as exc:
            del sys.modules[_MODULE_NAME]
            raise DialectError(f"generated dialect {path} does not import: {exc}") from exc
        _loaded = module
        return module
