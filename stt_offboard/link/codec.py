"""Sans-IO MAVLink 2 codec: bytes in → messages out; message in → bytes out.

A thin owner of one pymavlink ``MAVLink`` object (our generated dialect) used without its
``file``: we never call ``send`` or ``recv``. One codec per link, because it owns the outgoing
sequence number, the parser's buffer and the signing streams.

Parsing is pymavlink's with ``robust_parsing`` on, plus three things pymavlink lacks:

* **Never raises.** Anything pymavlink throws becomes ``BadData(INTERNAL)`` and resets the
  buffer.
* **Resynchronisation.** pymavlink drops a whole frame's worth of bytes when a frame fails its
  CRC, so a false start-of-frame byte in noise swallows the good frames behind it. We consume
  only the marker byte and rescan the rest, as a byte-wise parser must on a serial line.
* **Datagram boundaries.** ``receive_datagram`` knows no more bytes of this datagram will come,
  so a frame cut short is reported as ``BadData(TRUNCATED)`` (byte by byte until a good frame
  is found) instead of waiting to be glued to the next datagram.

**Pre-filter (datagrams).** With ``wanted_msg_ids`` set (the session sets the ids it has
handlers for), a datagram that is an exact sequence of well-formed MAVLink 2 / 1 frames
(markers, lengths and incompat flags consistent, no bytes left over) has its frames of other
ids counted (``rx_filtered``) and dropped on the header alone, before pymavlink decodes or
CRC-checks anything; their sequence numbers still feed the loss accounting. Anything else —
noise, a truncated frame, unknown incompat flags — goes whole through the robust parser, so
resynchronisation and the signing rules are untouched for every frame that is used: a frame
of interest is always fully checked (CRC, signature, unsigned-while-required), and a dropped
frame never reaches pymavlink's signing state (its replay timestamps cannot move).

**Fast path (datagrams, no signing).** Ids in ``fast_msg_ids`` (the session asks for
STT_OBSTACLE: 10,000 a second with 1,000 obstacles at 10 Hz) are not handed to pymavlink: the
frame's CRC (X.25 with the message's CRC_EXTRA, as pymavlink) is checked and its payload
unpacked with the message's own ``struct`` (zero-extended when MAVLink 2 trimmed it), giving a
``FastFrame`` with the field values pymavlink would have decoded (equivalence-tested on random
messages). A frame that fails the CRC sends the whole datagram to the robust parser.

Accounting invariant (tested by the fuzz test): for datagrams, every input byte ends up in
exactly one of ``rx_message_bytes``, ``rx_bad_bytes`` or ``rx_filtered_bytes``.
"""

from __future__ import annotations

import re
import types
from collections.abc import Sequence
from dataclasses import dataclass, field
from operator import itemgetter
from typing import Any, NamedTuple

import numpy as np

from stt_offboard.core._jit import HAVE_NUMBA, kernel, release_link_ir
from stt_offboard.link.dialect import load_dialect
from stt_offboard.link.events import BadData, BadDataKind
from stt_offboard.link.signing import SigningConfig, signing_timestamp

__all__ = ["BATCH_MIN_DATAGRAMS", "CodecCounters", "FastBatch", "FastFrame", "MavlinkCodec",
           "Message"]

# A decoded pymavlink message (``MAVLink_message`` subclass of the generated dialect, or
# ``MAVLink_unknown`` for ids outside it). pymavlink is untyped, hence Any.
Message = Any

_MARKER_V1 = 0xFE
_MARKER_V2 = 0xFD
_IFLAG_SIGNED = 0x01

_mcrf4xx: Any
try:  # pymavlink uses the same C implementation when it is installed
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx
except ImportError:  # pragma: no cover - fastcrc is a pymavlink extra
    _mcrf4xx = None


_CRC_EXTRA_BYTES = tuple(bytes((i,)) for i in range(256))  # no allocation per frame
_HEADER_PAD = bytes(10)  # after a batch's bytes: a header read of a short datagram stays inside


def _mcrf4xx_table() -> np.ndarray:
    """CRC-16/MCRF4XX (X.25, reflected polynomial 0x8408) by byte: MAVLink's frame CRC."""
    table = np.zeros(256, np.int64)
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0x8408 if c & 1 else c >> 1
        table[i] = c
    return table


_CRC_TABLE = _mcrf4xx_table()
_CLS_ONE_BY_ONE, _CLS_FAST, _CLS_FILTERED = 0, 1, 2


@kernel
def _batch_kernel(raw: np.ndarray, starts: np.ndarray, lens: np.ndarray, fast_id: int,
                  full: int, crc_extra: int, table: np.ndarray, wanted_lut: np.ndarray,
                  wanted_high: bool, cls: np.ndarray, hdr: np.ndarray, cont: np.ndarray) -> None:
    """Classify each datagram of a batch (``raw``: their bytes back to back, 10 bytes of pad
    after the last; ``starts``/``lens``): ``_CLS_FAST`` one clean unsigned MAVLink 2 frame of
    ``fast_id``, untrimmed (``full`` bytes), CRC good (with ``crc_extra``); ``_CLS_FILTERED``
    one such frame of an id not wanted (``wanted_lut`` by id below 2**16; ids above are
    unwanted unless ``wanted_high``); else ``_CLS_ONE_BY_ONE`` (the parser's business). The
    same tests as ``_prefilter``'s one-frame case. ``hdr``: sequence, system, component
    bytes of each (meaningful for the first two classes only). ``cont[i]`` 1: datagram i and
    the one before are both of those classes, from one sender, i's sequence number next."""
    for i in range(starts.shape[0]):
        s = starts[i]
        n = lens[i]
        cls[i] = 0
        hdr[i, 0] = raw[s + 4]
        hdr[i, 1] = raw[s + 5]
        hdr[i, 2] = raw[s + 6]
        if n < 12 or raw[s] != 0xFD or raw[s + 2] != 0 or np.int64(raw[s + 1]) + 12 != n:
            continue
        mid = np.int64(raw[s + 7]) | (np.int64(raw[s + 8]) << 8) | (np.int64(raw[s + 9]) << 16)
        if mid == fast_id:
            if n == full:
                crc = np.int64(0xFFFF)
                for j in range(s + 1, s + n - 2):
                    crc = (crc >> 8) ^ table[(crc ^ raw[j]) & 0xFF]
                crc = (crc >> 8) ^ table[(crc ^ crc_extra) & 0xFF]
                if crc == (np.int64(raw[s + n - 2]) | (np.int64(raw[s + n - 1]) << 8)):
                    cls[i] = 1
        elif mid >= 65536:
            if not wanted_high:
                cls[i] = 2
        elif not wanted_lut[mid]:
            cls[i] = 2
    cont[0] = 0
    for i in range(1, starts.shape[0]):
        cont[i] = (cls[i] != 0 and cls[i - 1] != 0 and hdr[i, 1] == hdr[i - 1, 1]
                   and hdr[i, 2] == hdr[i - 1, 2]
                   and np.int64(hdr[i, 0]) == (np.int64(hdr[i - 1, 0]) + 1) & 0xFF)


_batch_kernel_warm = False


def warm_up_batch_kernel() -> None:
    """Compile (or load from the disk cache) the batch classifier's one specialisation with the
    arrays ``_receive_batch`` passes, then lock it and free its IR (``_jit.release_link_ir``),
    so that no receive in flight compiles. The runtime calls this before arming."""
    global _batch_kernel_warm
    if _batch_kernel_warm or not HAVE_NUMBA:
        return
    raw = np.frombuffer(bytes(22), np.uint8)
    cls, hdr, cont = np.zeros(1, np.int8), np.zeros((1, 3), np.uint8), np.zeros(1, np.int8)
    _batch_kernel(raw, np.zeros(1, np.int64), np.full(1, 12, np.int64), 1, 12, 0, _CRC_TABLE,
                  np.zeros(1 << 16, np.bool_), False, cls, hdr, cont)
    getattr(_batch_kernel, "disable_compile")()  # noqa: B009 - numba Dispatcher, not typed
    release_link_ir(_batch_kernel)
    _batch_kernel_warm = True


def _x25(data: bytes, crc_extra: int) -> int:
    """MAVLink's CRC-16/MCRF4XX of ``data`` followed by the CRC_EXTRA byte."""
    if _mcrf4xx is not None:
        return int(_mcrf4xx(_CRC_EXTRA_BYTES[crc_extra], _mcrf4xx(data)))
    from pymavlink.generator.mavcrc import x25crc

    c = x25crc(data)
    c.accumulate(bytes((crc_extra,)))
    return int(c.crc)


class FastFrame(NamedTuple):
    """A frame decoded by the codec's fast path (see the module docstring): the sender's ids
    and the payload's values in the message's ``fieldnames`` order."""

    msg_id: int
    src_system: int
    src_component: int
    seq: int
    values: tuple[Any, ...]


class FastBatch(NamedTuple):
    """Consecutive datagrams of one fast-path id decoded in one numpy pass
    (``MavlinkCodec.receive_datagrams``): the frames' sender ids and sequence numbers, and
    their payloads (untrimmed) as the rows of one byte matrix; ``fields`` reads it as a
    structured array of the message's fields (by name, wire order)."""

    msg_id: int
    src_system: np.ndarray  # (k,) uint8
    src_component: np.ndarray  # (k,) uint8
    seq: np.ndarray  # (k,) uint8
    payload: np.ndarray  # (k, payload size) uint8, C order
    dtype: np.dtype[Any]  # the payload's structured dtype

    @property
    def fields(self) -> np.ndarray:
        return self.payload.view(self.dtype).reshape(len(self.payload))


# Fewer datagrams than this in one call go one by one (receive_datagram): numpy's fixed cost
# per call (~25 us for the batch's dozen array operations) is a few datagrams' worth.
BATCH_MIN_DATAGRAMS = 8

_STRUCT_TO_NUMPY = {"Q": "<u8", "q": "<i8", "I": "<u4", "i": "<i4", "H": "<u2", "h": "<i2",
                    "B": "u1", "b": "i1", "f": "<f4", "d": "<f8"}


def _payload_dtype(unpacker: Any, names: Sequence[str]) -> np.dtype[Any]:
    """The numpy structured dtype of a payload ``struct`` format (little-endian, packed)."""
    codes = re.findall(r"[A-Za-z]", str(unpacker.format))
    dt = np.dtype([(n, _STRUCT_TO_NUMPY[c]) for n, c in zip(names, codes, strict=True)])
    if dt.itemsize != unpacker.size:
        raise ValueError(f"payload dtype {dt} does not match struct {unpacker.format}")
    return dt


@dataclass(frozen=True, slots=True)
class _FastType:
    unpacker: Any  # struct.Struct of the payload, wire order
    crc_extra: int
    order: tuple[int, ...]  # fieldnames index -> wire index
    identity: bool
    pick: Any = None  # operator.itemgetter(*order): wire tuple -> fieldnames order, one call
    dtype: Any = None  # numpy structured dtype of the whole (untrimmed) payload, wire order


@dataclass(slots=True)
class CodecCounters:
    """Running totals for link-quality monitoring and tests."""

    rx_bytes: int = 0
    rx_messages: int = 0  # every decoded frame, including unknown ids
    rx_message_bytes: int = 0
    rx_unknown: int = 0  # valid frames with an id our dialect does not know
    rx_bad: int = 0  # BadData events of every kind
    rx_bad_bytes: int = 0
    rx_rejected_signature: int = 0  # BAD signature or replayed timestamp
    rx_rejected_unsigned: int = 0  # unsigned while signing is required
    rx_seq_lost: int = 0  # frames missing per the per-source sequence numbers
    rx_seq_late: int = 0  # frames older than the newest seen (UDP reordering, duplicates)
    rx_filtered: int = 0  # frames dropped by the pre-filter (id not wanted), never decoded
    rx_filtered_bytes: int = 0
    tx_messages: int = 0
    tx_bytes: int = 0
    bad_by_kind: dict[BadDataKind, int] = field(default_factory=dict)


def _classify(reason: str) -> BadDataKind:
    if reason == "Bad prefix":
        return BadDataKind.BAD_PREFIX
    if "CRC" in reason:
        return BadDataKind.CRC
    if "length" in reason or "unpack MAVLink header" in reason:
        return BadDataKind.LENGTH
    if "incompat_flags" in reason:
        return BadDataKind.INCOMPAT_FLAGS
    if "signature" in reason:
        return BadDataKind.SIGNATURE
    return BadDataKind.PAYLOAD


# Kinds where the frame boundary itself is suspect: rescan from the byte after the marker.
_RESYNC_KINDS = frozenset({BadDataKind.CRC, BadDataKind.LENGTH, BadDataKind.INCOMPAT_FLAGS})


class MavlinkCodec:
    """Parse and build MAVLink 2 frames for one link (sans-IO).

    Args:
        src_system: our MAVLink system id (1..255) stamped on every frame we encode.
        src_component: our component id (0..255), e.g. 191 MAV_COMP_ID_ONBOARD_COMPUTER.
        signing: sign outgoing frames / check incoming ones; ``None`` disables signing.

    Attributes:
        mav: the dialect's pymavlink ``MAVLink`` object, for building messages
            (``codec.mav.heartbeat_encode(...)``); do not call its ``send``.
        dialect: the generated dialect module (constants such as ``MAV_CMD_NAV_LAND``).
        counters: ``CodecCounters``.
    """

    def __init__(
        self, src_system: int, src_component: int, *, signing: SigningConfig | None = None
    ) -> None:
        if not 1 <= src_system <= 255:
            raise ValueError(f"src_system must be 1..255, got {src_system}")
        if not 0 <= src_component <= 255:
            raise ValueError(f"src_component must be 0..255, got {src_component}")
        self.dialect: types.ModuleType = load_dialect()
        self.mav = self.dialect.MAVLink(None, src_system, src_component)
        self.mav.robust_parsing = True
        self.counters = CodecCounters()
        self.signing = signing
        self._last_seq: dict[tuple[int, int], int] = {}
        self._seq_missing: dict[tuple[int, int], set[int]] = {}  # counted lost, < 128 back
        self._verified_ts: dict[tuple[int, int, int], int] = {}
        # Checks framing only (no signing state): see _hidden_frame_offset.
        self._scratch = self.dialect.MAVLink(None, src_system, src_component)
        # Message ids to decode from datagrams; None: all (see the module docstring).
        self.wanted_msg_ids: frozenset[int] | None = None
        # receive_datagrams takes this many or more in one numpy pass (tests set it out of
        # reach to get the one-by-one path as the oracle)
        self.batch_min_datagrams = BATCH_MIN_DATAGRAMS
        self._wanted_key: frozenset[int] | None = None  # wanted_msg_ids as an array, cached
        self._wanted_lut = np.zeros(1 << 16, np.bool_)
        self._wanted_high = False
        self._fast: dict[int, _FastType] = {}
        if signing is not None:
            s = self.mav.signing
            s.secret_key = bytes(signing.key)
            s.link_id = signing.link_id
            s.sign_outgoing = signing.sign_outgoing
            s.timestamp = signing_timestamp(signing.initial_unix_time_s)
            # pymavlink asks this for every frame that failed or lacked a signature. We accept
            # here and re-check in _accept: pymavlink cannot tell the callback whether the
            # frame was unsigned (acceptable) or badly signed (never acceptable).
            s.allow_unsigned_callback = lambda _mav, _msg_id: True

    # ------------------------------------------------------------------ receive
    def receive(self, data: bytes) -> list[Message | BadData]:
        """Feed stream bytes (serial, TCP); returns complete messages and bad data, in order.

        A partial frame at the end stays buffered for the next call. Never raises.
        """
        out: list[Message | BadData] = []
        self.counters.rx_bytes += len(data)
        self._parse(bytes(data), out)
        return out

    def receive_datagram(self, data: bytes) -> list[Message | FastFrame | BadData]:
        """Feed one whole datagram (UDP): like ``receive`` but nothing is carried over.

        Bytes left in an incomplete frame are rescanned one at a time (a good frame may hide
        behind a false marker) and what remains is reported as ``BadData(TRUNCATED)``.
        """
        wanted = self.wanted_msg_ids
        if wanted is None or self.mav.buf_len() > 0:
            out = self.receive(data)
        else:
            out = []
            data = bytes(data)
            self.counters.rx_bytes += len(data)
            self._prefilter(data, wanted, out)
            if self.mav.buf_index == len(self.mav.buf):  # nothing left buffered: no flush
                return out
        self._flush(out)
        return out


    def receive_datagrams(self, datagrams: Sequence[bytes]
                          ) -> list[Message | FastFrame | FastBatch | BadData]:
        """``receive_datagram`` of each, in order, except that (with the pre-filter on, no
        signing, one fast id, and at least ``BATCH_MIN_DATAGRAMS`` datagrams) the datagrams
        that are one clean unsigned MAVLink 2 frame each are taken in one numpy pass: a run
        of them gives its fast-id frames as one ``FastBatch`` (CRC checked per frame) and
        counts its unwanted ones as filtered; everything else goes one by one as before.
        Same items, counters and sequence accounting as one by one (equivalence-tested)."""
        fast = self._fast if self.signing is None else {}
        wanted = self.wanted_msg_ids
        n = len(datagrams)
        if (n < self.batch_min_datagrams or len(fast) != 1 or wanted is None
                or self.mav.buf_len()):
            out: list[Message | FastFrame | FastBatch | BadData] = []
            for d in datagrams:
                out.extend(self.receive_datagram(d))
            return out
        return self._receive_batch(datagrams, fast, wanted)

    def _receive_batch(self, datagrams: Sequence[bytes], fast: dict[int, _FastType],
                       wanted: frozenset[int]
                       ) -> list[Message | FastFrame | FastBatch | BadData]:
        ((fast_id, ft),) = fast.items()
        size = ft.unpacker.size
        full = size + 12
        n = len(datagrams)
        lens = np.fromiter(map(len, datagrams), np.int64, n)
        raw = np.frombuffer(b"".join([*datagrams, _HEADER_PAD]), np.uint8)
        starts = np.zeros(n, np.int64)
        np.cumsum(lens[:-1], out=starts[1:])
        if self._wanted_key is not wanted:
            self._wanted_key = wanted
            self._wanted_lut = np.zeros(1 << 16, np.bool_)  # ids < 2**16: all of common.xml
            self._wanted_lut[[i for i in wanted if i < 1 << 16]] = True
            self._wanted_high = any(i >= 1 << 16 for i in wanted)
        cls = np.empty(n, np.int8)
        hdr = np.empty((n, 3), np.uint8)  # seq, sys, comp
        cont = np.empty(n, np.int8)
        _batch_kernel(raw, starts, lens, fast_id, full, ft.crc_extra, _CRC_TABLE,
                      self._wanted_lut, self._wanted_high, cls, hdr, cont)
        is_fast = cls == _CLS_FAST
        vector = cls != _CLS_ONE_BY_ONE
        out: list[Message | FastFrame | FastBatch | BadData] = []
        c = self.counters
        if bool(vector.all()):
            bounds = [(0, n)]
        else:
            flags = vector.tolist()
            bounds = []
            i = 0
            while i < n:
                if not flags[i]:
                    bounds.append((i, -1))
                    i += 1
                    continue
                j = i + 1
                while j < n and flags[j]:
                    j += 1
                bounds.append((i, j))
                i = j
        offs = np.arange(10, 10 + size)
        for i, j in bounds:
            if j < 0:
                out.extend(self.receive_datagram(datagrams[i]))
                continue
            h = hdr[i:j]
            sel = is_fast[i:j]
            k = int(np.count_nonzero(sel))
            run_bytes = int(starts[j - 1] + lens[j - 1] - starts[i])
            c.rx_bytes += run_bytes
            self._track_seq_run(h, bool(cont[i + 1 : j].all()))
            if k < j - i:
                c.rx_filtered += j - i - k
                c.rx_filtered_bytes += run_bytes - k * full
            if k:
                c.rx_messages += k
                c.rx_message_bytes += k * full
                if k < j - i:
                    h = h[sel]
                    rows = raw[starts[i:j][sel][:, None] + offs]
                else:
                    rows = raw[starts[i:j][:, None] + offs]
                out.append(FastBatch(fast_id, h[:, 1], h[:, 2], h[:, 0], rows, ft.dtype))
        return out

    def _track_seq_run(self, h: np.ndarray, consecutive: bool) -> None:
        """``_track_seq_ids`` over a run of frames in order (``h``: their sequence, system and
        component bytes). A run from one sender whose numbers follow one another
        (``consecutive``, from the batch kernel) and continue its newest with nothing counted
        missing (the common case) only moves the newest; anything else goes frame by frame."""
        if consecutive:
            key = (int(h[0, 1]), int(h[0, 2]))
            last = self._last_seq.get(key)
            if (last is not None and not self._seq_missing.get(key)
                    and int(h[0, 0]) == (last + 1) & 0xFF):
                self._last_seq[key] = int(h[-1, 0])
                return
        for q, sys_id, comp_id in h.tolist():
            self._track_seq_ids(sys_id, comp_id, q)

    def _prefilter(self, data: bytes, wanted: frozenset[int], out: list[Message | BadData]) -> None:
        """Parse ``data`` into ``out``: whole through the robust parser unless it tiles exactly
        into frames; then frames of unwanted ids are counted and dropped, fast-path ids are
        decoded here, and runs of the other frames go to the parser, all in wire order."""
        n = len(data)
        fast = self._fast if self.signing is None else {}
        if n >= 12 and data[0] == _MARKER_V2 and not data[2] and data[1] + 12 == n:
            # One unsigned MAVLink 2 frame (PX4 and the fake: most datagrams): no tiling walk.
            msg_id = data[7] | data[8] << 8 | data[9] << 16
            ft = fast.get(msg_id)
            if ft is None and msg_id in wanted:
                return self._parse(data, out)
            if ft is not None:
                if _x25(data[1:-2], ft.crc_extra) != data[-2] | data[-1] << 8:
                    return self._parse(data, out)
                payload = data[10:-2]
                size = ft.unpacker.size
                if len(payload) < size:
                    payload += bytes(size - len(payload))
                t = ft.unpacker.unpack(payload[:size])
                values = t if ft.identity else ft.pick(t)
                self.counters.rx_messages += 1
                self.counters.rx_message_bytes += n
                out.append(FastFrame(msg_id, data[5], data[6], data[4], values))
            else:
                self.counters.rx_filtered += 1
                self.counters.rx_filtered_bytes += n
            self._track_seq_ids(data[5], data[6], data[4])
            return None
        frames: list[tuple[int, int, int, int, int, int]] = []  # start, end, id, sys, comp, seq
        i = 0
        while i < n:
            marker = data[i]
            if marker == _MARKER_V2:
                if i + 10 > n or data[i + 2] & ~_IFLAG_SIGNED:
                    return self._parse(data, out)
                end = i + data[i + 1] + (25 if data[i + 2] & _IFLAG_SIGNED else 12)
                msg_id = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
                sys_id, comp_id, seq = data[i + 5], data[i + 6], data[i + 4]
            elif marker == _MARKER_V1:
                if i + 6 > n:
                    return self._parse(data, out)
                end = i + data[i + 1] + 8
                msg_id, sys_id, comp_id, seq = data[i + 5], data[i + 3], data[i + 4], data[i + 2]
            else:
                return self._parse(data, out)
            if end > n:
                return self._parse(data, out)
            ft = fast.get(msg_id)
            if ft is not None and (
                marker != _MARKER_V2
                or data[i + 2]
                or _x25(data[i + 1 : end - 2], ft.crc_extra)
                != data[end - 2] | data[end - 1] << 8
            ):
                return self._parse(data, out)  # not a clean fast frame: trust nothing here
            frames.append((i, end, msg_id, sys_id, comp_id, seq))
            i = end
        c = self.counters
        run_start = run_end = -1
        for start, end, msg_id, sys_id, comp_id, seq in frames:
            ft = fast.get(msg_id)
            if ft is None and msg_id in wanted:
                if run_start < 0:
                    run_start = start
                run_end = end
                continue
            if run_start >= 0:  # the parser's run of frames before this one
                self._parse(data[run_start:run_end], out)
                self._flush(out)
                run_start = -1
            if ft is None:
                c.rx_filtered += 1
                c.rx_filtered_bytes += end - start
            else:
                payload = data[start + 10 : end - 2]
                size = ft.unpacker.size
                if len(payload) < size:
                    payload += bytes(size - len(payload))
                t = ft.unpacker.unpack(payload[:size])
                values = t if ft.identity else ft.pick(t)
                c.rx_messages += 1
                c.rx_message_bytes += end - start
                out.append(FastFrame(msg_id, sys_id, comp_id, seq, values))
            self._track_seq_ids(sys_id, comp_id, seq)
        if run_start >= 0:
            if run_start == 0 and run_end == n:
                self._parse(data, out)
            else:
                self._parse(data[run_start:run_end], out)
    def reset_parser(self) -> list[BadData]:
        """Drop buffered bytes (e.g. after a serial reconnect), reporting them as truncated."""
        out: list[Message | BadData] = []
        self._flush(out)
        return [e for e in out if isinstance(e, BadData)]

    @property
    def buffered_bytes(self) -> int:
        return int(self.mav.buf_len())

    @property
    def fast_msg_ids(self) -> frozenset[int]:
        return frozenset(self._fast)

    @fast_msg_ids.setter
    def fast_msg_ids(self, ids: frozenset[int]) -> None:
        """Decode these ids on the fast path (only with signing off, only for ``wanted_msg_ids``
        and messages of scalar numeric fields; others stay with pymavlink)."""
        fast: dict[int, _FastType] = {}
        for msg_id in ids:
            cls = self.dialect.mavlink_map.get(msg_id)
            if cls is None or any(n != 1 for n in cls.lengths) or "char" in cls.fieldtypes:
                raise ValueError(f"message id {msg_id} cannot use the codec's fast path")
            order = tuple(int(i) for i in cls.orders)
            fast[msg_id] = _FastType(cls.unpacker, int(cls.crc_extra), order,
                                     order == tuple(range(len(order))), itemgetter(*order),
                                     _payload_dtype(cls.unpacker, cls.ordered_fieldnames))
        self._fast = fast

    def _parse(self, data: bytes, out: list[Message | BadData]) -> None:
        mav = self.mav
        try:
            m = mav.parse_char(data)
            while m is not None:
                self._handle(m, out)
                m = mav.parse_char(b"")
        except Exception as exc:  # pymavlink is not robust against everything; we must be
            rest = bytes(mav.buf[mav.buf_index :])
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = self.dialect.HEADER_LEN_V1 + 2
            self._bad(out, BadDataKind.INTERNAL, f"{type(exc).__name__}: {exc}", rest)

    def _flush(self, out: list[Message | BadData]) -> None:
        mav = self.mav
        while mav.buf_len() > 0:
            # The frame at buf_index cannot complete: its first byte is junk. Drop it, rescan.
            start = mav.buf_index
            junk = bytes(mav.buf[start : start + 1])
            mav.buf_index += 1
            mav.expected_length = self.dialect.HEADER_LEN_V1 + 2
            if mav.buf_len() == 0:
                mav.buf = bytearray()
                mav.buf_index = 0
            if out and isinstance(out[-1], BadData) and out[-1].kind is BadDataKind.TRUNCATED:
                prev = out.pop()
                self.counters.rx_bad -= 1  # merged into one event below
                self.counters.bad_by_kind[BadDataKind.TRUNCATED] -= 1
                self.counters.rx_bad_bytes -= len(prev.data)
                junk = prev.data + junk
            self._bad(out, BadDataKind.TRUNCATED, "datagram ended inside a frame", junk)
            self._parse(b"", out)

    def _handle(self, m: Message, out: list[Message | BadData]) -> None:
        if m.get_type() == "BAD_DATA":
            data = bytes(m.data)
            kind = _classify(str(m.reason))
            if kind is BadDataKind.SIGNATURE and data and not self._frame_signed(data):
                kind = BadDataKind.UNSIGNED
            if kind in _RESYNC_KINDS and len(data) > 1:
                self._rewind(data)
                data = data[:1]
            self._bad(out, kind, str(m.reason), data)
            return
        frame = bytes(m.get_msgbuf())
        if m.get_type().startswith("UNKNOWN_"):
            k = self._hidden_frame_offset(frame)
            if k is not None:
                self._rewind(frame, k)
                self._bad(
                    out, BadDataKind.UNVERIFIED, "unknown-id frame hides a valid frame", frame[:k]
                )
                return
        if self.signing is not None and not self._accept(m, frame):
            return self._handle_rejected(m, frame, out)
        c = self.counters
        c.rx_messages += 1
        c.rx_message_bytes += len(frame)
        if m.get_type().startswith("UNKNOWN_"):
            c.rx_unknown += 1
        self._track_seq(m)
        out.append(m)

    def _handle_rejected(self, m: Message, frame: bytes, out: list[Message | BadData]) -> None:
        if self._frame_signed(frame):
            self._undo_replay_window(frame)
            self._bad(out, BadDataKind.SIGNATURE, "signature did not verify", frame)
        else:
            self._bad(out, BadDataKind.UNSIGNED, f"unsigned {m.get_type()} rejected", frame)

    def _undo_replay_window(self, frame: bytes) -> None:
        """Restore the stream's replay timestamp after a frame that failed verification.

        pymavlink's ``check_signature`` stores a frame's timestamp *before* it checks the
        signature, so one forged frame with a huge timestamp would make every genuine frame of
        that stream look replayed. We keep the last verified timestamp per stream and put it back.
        """
        key = (frame[-13], frame[5], frame[6])  # link_id, sysid, compid (MAVLink 2 header)
        good = self._verified_ts.get(key)
        if good is None:
            self.mav.signing.stream_timestamps.pop(key, None)
        else:
            self.mav.signing.stream_timestamps[key] = good

    def _remember_verified(self, frame: bytes) -> None:
        key = (frame[-13], frame[5], frame[6])
        self._verified_ts[key] = int.from_bytes(frame[-12:-6], "little")

    def _accept(self, m: Message, frame: bytes) -> bool:
        """Signing policy on a frame pymavlink decoded (the callback let everything through)."""
        assert self.signing is not None
        if self._frame_signed(frame):
            ok = bool(getattr(m, "_signed", False))  # carried a signature: it must verify
            if ok:
                self._remember_verified(frame)
            return ok
        if not self.signing.require_signed:
            return True
        return int(m.get_msgId()) in self.signing.unsigned_allowed_msg_ids

    @staticmethod
    def _frame_signed(frame: bytes) -> bool:
        return len(frame) > 2 and frame[0] == _MARKER_V2 and bool(frame[2] & _IFLAG_SIGNED)

    def _hidden_frame_offset(self, frame: bytes) -> int | None:
        """Offset of a CRC-valid frame of a *known* id starting inside ``frame``, if any.

        pymavlink returns frames of ids outside the dialect before checking the CRC (it cannot:
        CRC_EXTRA is per id), so any false start byte in noise followed by a random id looks
        like a valid unknown message and swallows up to 280 bytes. We keep such a frame only
        if no verifiable frame starts inside it (the one starting there may extend into the
        unread bytes). Runs only for unknown ids, which PX4 rarely sends.
        """
        data = frame + bytes(self.mav.buf[self.mav.buf_index :])
        for k in range(1, len(frame)):
            marker = data[k]
            if marker != _MARKER_V2 and marker != _MARKER_V1:
                continue
            if len(data) < k + 3:
                return None
            if marker == _MARKER_V2:
                total = data[k + 1] + 12 + (13 if data[k + 2] & _IFLAG_SIGNED else 0)
            else:
                total = data[k + 1] + 8
            if len(data) < k + total:
                continue
            try:
                m = self._scratch.decode(bytearray(data[k : k + total]))
            except Exception:  # not a frame: keep looking
                continue
            if not m.get_type().startswith("UNKNOWN_"):
                return k
        return None

    def _rewind(self, frame: bytes, k: int = 1) -> None:
        """Put ``frame[k:]`` back in front of the parser's unread bytes."""
        mav = self.mav
        n = len(frame) - k
        if mav.buf_index >= n and bytes(mav.buf[mav.buf_index - n : mav.buf_index]) == frame[k:]:
            mav.buf_index -= n
        else:  # pymavlink already emptied its buffer
            mav.buf = bytearray(frame[k:]) + mav.buf[mav.buf_index :]
            mav.buf_index = 0
        mav.expected_length = self.dialect.HEADER_LEN_V1 + 2

    def _bad(
        self, out: list[Message | BadData], kind: BadDataKind, reason: str, data: bytes
    ) -> None:
        c = self.counters
        c.rx_bad += 1
        c.rx_bad_bytes += len(data)
        c.bad_by_kind[kind] = c.bad_by_kind.get(kind, 0) + 1
        if kind is BadDataKind.SIGNATURE:
            c.rx_rejected_signature += 1
        elif kind is BadDataKind.UNSIGNED:
            c.rx_rejected_unsigned += 1
        out.append(BadData(kind, reason, data))

    def _track_seq(self, m: Message) -> None:
        """Loss from the 8-bit sequence number, robust to reordering (UDP) and duplicates.

        A frame behind the newest one used to count as a ~255-frame gap, so every reordered
        datagram reported hundreds of phantom losses. Now: a late frame whose number was
        counted missing (within 128 of the newest) fills its gap (``rx_seq_late``); a repeat
        of the newest is a duplicate. Anything else ahead of or far behind the newest is a gap
        (an outage of ≥ 128 frames cannot be told apart in 8 bits, so it counts modulo 256).
        """
        self._track_seq_ids(int(m.get_srcSystem()), int(m.get_srcComponent()), int(m.get_seq()))

    def _track_seq_ids(self, sys_id: int, comp_id: int, seq: int) -> None:
        # Invariant: the missing set holds only numbers within 128 behind the newest, kept in
        # O(1) per frame (numbers age out one by one as the newest advances), so a link with
        # ongoing loss costs what a clean one does (it used to rebuild the set every frame).
        key = (sys_id, comp_id)
        last = self._last_seq.get(key)
        if last is None:
            self._last_seq[key] = seq
            return
        missing = self._seq_missing.get(key)
        if seq == (last + 1) & 0xFF:  # in order: the common case
            self._last_seq[key] = seq
            if missing:
                missing.discard((seq - 128) & 0xFF)  # now 128 behind the newest: forget it
            return
        c = self.counters
        if missing is None:
            missing = self._seq_missing[key] = set()
        if seq == last or seq in missing:  # a duplicate, or late after its successor
            c.rx_seq_late += 1
            if seq in missing:
                missing.discard(seq)
                c.rx_seq_lost -= 1
            return
        gap = (seq - last - 1) % 256
        c.rx_seq_lost += gap
        self._last_seq[key] = seq
        if gap >= 128:
            missing.clear()  # outage: too far back to recognise late frames
            return
        if missing:  # forget what the jump moved 128 or more behind the newest
            for i in range(gap + 1):
                missing.discard((last - 127 + i) & 0xFF)
        missing.update((last + 1 + i) & 0xFF for i in range(gap))

    # ------------------------------------------------------------------ send
    def encode(self, msg: Message) -> bytes:
        """Frame ``msg`` (from ``codec.mav.*_encode``) with our ids and the next sequence number.

        Signs the frame when signing is configured with ``sign_outgoing``.
        """
        buf: bytes = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.counters.tx_messages += 1
        self.counters.tx_bytes += len(buf)
        return buf

    def advance_signing_clock(self, unix_time_s: float) -> None:
        """Raise the signing timestamp to ``unix_time_s`` (never lowers it: replay protection)."""
        if self.signing is None:
            return
        ts = signing_timestamp(unix_time_s)
        if ts > self.mav.signing.timestamp:
            self.mav.signing.timestamp = ts

    @property
    def src_system(self) -> int:
        return int(self.mav.srcSystem)

    @property
    def src_component(self) -> int:
        return int(self.mav.srcComponent)
