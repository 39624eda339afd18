"""Many UDP datagrams per system call: Linux's ``recvmmsg(2)`` for UdpTransport (via ctypes).

Why: at 15,000 datagrams/s a Python ``recvfrom`` per datagram (the system call and the Python
around it, ~2-3 µs each on the benchmark machine) was the largest single share of the app's
CPU (docs/benchmark.md). ``recvmmsg`` fills up to ``SLOTS`` preallocated buffers in one call;
the datagrams are then sliced out of one buffer and their senders compared as arrays.

Only for an IPv4 socket on Linux with a libc that has ``recvmmsg`` (``MultiReceiver.create``
returns None otherwise, and the transport keeps ``recvfrom``; ``STT_OFFBOARD_NO_RECVMMSG=1``
forces that, for tests of both paths). A datagram longer than ``SLOT_BYTES`` is cut by the
kernel (MSG_TRUNC): it is dropped and counted (``truncated``) — a MAVLink datagram is one frame
of at most 280 bytes from PX4, or a few frames packed by a router up to the network's MTU.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
import socket
import sys
from typing import Any

import numpy as np

__all__ = ["SLOTS", "SLOT_BYTES", "MultiReceiver"]

SLOTS = 64  # datagrams per system call
SLOT_BYTES = 8192  # per datagram: longer ones are truncated by the kernel, dropped, counted
_SOCKADDR_IN = 16
_MSG_DONTWAIT = getattr(socket, "MSG_DONTWAIT", 0x40)
_MSG_TRUNC = getattr(socket, "MSG_TRUNC", 0x20)


class _Iovec(ctypes.Structure):
    _fields_ = [("iov_base", ctypes.c_void_p), ("iov_len", ctypes.c_size_t)]


class _Msghdr(ctypes.Structure):
    _fields_ = [("msg_name", ctypes.c_void_p), ("msg_namelen", ctypes.c_uint32),
                ("msg_iov", ctypes.c_void_p), ("msg_iovlen", ctypes.c_size_t),
                ("msg_control", ctypes.c_void_p), ("msg_controllen", ctypes.c_size_t),
                ("msg_flags", ctypes.c_int)]


class _Mmsghdr(ctypes.Structure):
    _fields_ = [("msg_hdr", _Msghdr), ("msg_len", ctypes.c_uint32)]


_recvmmsg: Any = None


def _libc_recvmmsg() -> Any:
    global _recvmmsg
    if _recvmmsg is None:
        name = ctypes.util.find_library("c") or "libc.so.6"
        fn = getattr(ctypes.CDLL(name, use_errno=True), "recvmmsg", None)
        if fn is None:
            _recvmmsg = False
        else:
            fn.restype = ctypes.c_int
            fn.argtypes = [ctypes.c_int, ctypes.c_void_p, ctypes.c_uint, ctypes.c_int,
                           ctypes.c_void_p]
            _recvmmsg = fn
    return _recvmmsg or None


class MultiReceiver:
    """Preallocated ``recvmmsg`` buffers for one socket (its file descriptor must stay open
    while this is used: UdpTransport drops it when it closes the socket)."""

    def __init__(self, fd: int, fn: Any) -> None:
        self._fd = fd
        self._fn = fn
        self._bufs = (ctypes.c_char * (SLOTS * SLOT_BYTES))()
        self._names = (ctypes.c_char * (SLOTS * _SOCKADDR_IN))()
        self._iovs = (_Iovec * SLOTS)()
        self._msgs = (_Mmsghdr * SLOTS)()
        base, names = ctypes.addressof(self._bufs), ctypes.addressof(self._names)
        for i in range(SLOTS):
            self._iovs[i].iov_base = base + i * SLOT_BYTES
            self._iovs[i].iov_len = SLOT_BYTES
            h = self._msgs[i].msg_hdr
            h.msg_name = names + i * _SOCKADDR_IN
            h.msg_namelen = _SOCKADDR_IN
            h.msg_iov = ctypes.addressof(self._iovs[i])
            h.msg_iovlen = 1
        # the kernel's results as arrays: lengths, flags and name lengths of every slot
        hdr = _Mmsghdr.msg_hdr.offset
        dt = np.dtype({"names": ["msg_namelen", "msg_flags", "msg_len"],
                       "formats": [np.uint32, np.int32, np.uint32],
                       "offsets": [hdr + _Msghdr.msg_namelen.offset,
                                   hdr + _Msghdr.msg_flags.offset, _Mmsghdr.msg_len.offset],
                       "itemsize": ctypes.sizeof(_Mmsghdr)})
        raw = (ctypes.c_uint8 * ctypes.sizeof(self._msgs)).from_buffer(self._msgs)
        self._view = np.frombuffer(memoryview(raw).cast("B"), dtype=dt)
        self._name_bytes = np.frombuffer(memoryview(self._names).cast("B"), np.uint8).reshape(
            SLOTS, _SOCKADDR_IN)
        self._data = memoryview(self._bufs).cast("B")
        self.truncated = 0

    @classmethod
    def create(cls, sock: socket.socket) -> MultiReceiver | None:
        """A receiver for ``sock``, or None where recvmmsg cannot be used (see the module)."""
        if (not sys.platform.startswith("linux") or os.environ.get("STT_OFFBOARD_NO_RECVMMSG")
                or sock.family != socket.AF_INET or sock.type != socket.SOCK_DGRAM):
            return None
        try:
            fn = _libc_recvmmsg()
        except OSError:
            return None
        return None if fn is None else cls(sock.fileno(), fn)

    @staticmethod
    def _count(runs: list[tuple[Any, int]], last_name: bytes, name: bytes, k: int) -> bytes:
        """Add ``k`` datagrams from sender ``name`` (port, address bytes) to ``runs``."""
        if runs and name == last_name:
            addr, n = runs[-1]
            runs[-1] = (addr, n + k)
        else:
            runs.append(((socket.inet_ntoa(name[2:]), name[0] << 8 | name[1]), k))
        return name

    def receive(self, max_datagrams: int
                ) -> tuple[list[bytes], list[tuple[Any, int]], bool]:
        """Up to ``max_datagrams`` datagrams waiting in the socket, in order: the datagrams,
        runs of (sender, count) as ``recvfrom`` would name the senders, and whether the socket
        was found empty. An error with nothing received raises OSError, as recvfrom does."""
        got: list[bytes] = []
        runs: list[tuple[Any, int]] = []
        last_name: bytes = b""
        data, view, names = self._data, self._view, self._name_bytes
        while len(got) < max_datagrams:
            want = min(SLOTS, max_datagrams - len(got))
            n = self._fn(self._fd, self._msgs, want, _MSG_DONTWAIT, None)
            if n < 0:
                err = ctypes.get_errno()
                if err in (errno.EAGAIN, errno.EWOULDBLOCK):
                    return got, runs, True
                if err == errno.EINTR:
                    continue
                if got:  # the error is reported again by the next call
                    return got, runs, False
                raise OSError(err, os.strerror(err))
            lens = view["msg_len"][:n].tolist()
            flags = view["msg_flags"][:n]
            view["msg_namelen"][:n] = _SOCKADDR_IN  # the kernel writes them back
            senders = names[:n, 2:8]  # port, IPv4 address
            idx: list[int] | range = range(n)
            trunc = (flags & _MSG_TRUNC) != 0
            if trunc.any():
                self.truncated += int(trunc.sum())
                idx = np.flatnonzero(~trunc).tolist()
            got += [data[i * SLOT_BYTES : i * SLOT_BYTES + lens[i]].tobytes() for i in idx]
            if len(idx) and bool((senders[1:] == senders[0]).all()):  # one sender: usual
                last_name = self._count(runs, last_name, senders[0].tobytes(), len(idx))
            else:
                for i in idx:
                    last_name = self._count(runs, last_name, senders[i].tobytes(), 1)
            if n < want:
                return got, runs, True
        return got, runs, False
