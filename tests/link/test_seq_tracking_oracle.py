"""The codec's sequence-loss tracker against a plain reference (the set rebuilt every frame,
as it was until the tracker was made O(1) per frame): same counters on random sequences with
loss, reordering, duplicates, outages and two senders."""

from __future__ import annotations

import random

from stt_offboard.link.codec import MavlinkCodec


class _Reference:
    """Newest number per sender; the numbers counted missing within 128 behind it."""

    def __init__(self) -> None:
        self.last: dict[tuple[int, int], int] = {}
        self.missing: dict[tuple[int, int], set[int]] = {}
        self.lost = 0
        self.late = 0

    def see(self, key: tuple[int, int], seq: int) -> None:
        last = self.last.get(key)
        if last is None:
            self.last[key] = seq
            return
        missing = self.missing.setdefault(key, set())
        if seq == last or seq in missing:
            self.late += 1
            if seq in missing:
                missing.discard(seq)
                self.lost -= 1
            return
        gap = (seq - last - 1) % 256
        self.lost += gap
        self.last[key] = seq
        if gap >= 128:
            missing.clear()
            return
        missing.update((last + 1 + i) % 256 for i in range(gap))
        self.missing[key] = {s for s in missing if (seq - s) % 256 < 128}


def test_tracker_counts_like_the_reference_on_random_links() -> None:
    rng = random.Random(20261220)
    checked = 0
    for _ in range(120):
        codec, ref = MavlinkCodec(1, 191), _Reference()
        seq = rng.randrange(256)
        p_gap, p_back, p_jump = rng.random() * 0.2, rng.random() * 0.1, rng.random() * 0.02
        for _ in range(rng.randrange(1, 700)):
            r = rng.random()
            if r < p_gap:
                seq = (seq + rng.randrange(2, 60)) & 0xFF
            elif r < p_gap + p_back:
                seq = (seq - rng.randrange(0, 30)) & 0xFF  # late or duplicate
            elif r < p_gap + p_back + p_jump:
                seq = rng.randrange(256)  # outage / reboot
            else:
                seq = (seq + 1) & 0xFF
            key = (1, rng.choice((1, 1, 1, 154)))
            codec._track_seq_ids(*key, seq)
            ref.see(key, seq)
            assert (codec.counters.rx_seq_lost, codec.counters.rx_seq_late) == \
                (ref.lost, ref.late)
            checked += 1
    assert checked > 20_000  # the random links were long enough to wrap many times


def test_in_order_frames_after_a_gap_age_the_missing_numbers_out() -> None:
    codec = MavlinkCodec(1, 191)
    for s in (0, 1, 5):  # 2, 3, 4 missing
        codec._track_seq_ids(1, 1, s)
    assert codec.counters.rx_seq_lost == 3
    for k in range(6, 6 + 130):  # in order past 128 behind the gap
        codec._track_seq_ids(1, 1, k & 0xFF)
    late = codec.counters.rx_seq_late
    codec._track_seq_ids(1, 1, 3)  # 3 is now > 128 behind the newest: a gap, not late
    assert codec.counters.rx_seq_late == late
    assert codec.counters.rx_seq_lost > 3
