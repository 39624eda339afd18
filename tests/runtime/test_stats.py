"""Loop statistics: rate, jitter p99, overruns in a row, pose age, compute time."""

from __future__ import annotations

import math

from stt_offboard.runtime.stats import LoopStats


def test_rate_and_jitter_of_a_jittery_50hz_loop() -> None:
    st = LoopStats()
    t = 0.0
    for k in range(1000):
        t += 0.02 + (0.003 if k % 50 == 0 else 0.0)  # 2 % of the periods 3 ms long
        st.tick(t, 100.0 + k % 3, 0.01, sent=True)
    assert 49.0 < st.rate_hz() < 50.0
    assert math.isclose(st.jitter_p99_ms(), 3.0, abs_tol=0.05)
    assert math.isclose(st.tick_us_mean(), 101.0, abs_tol=0.01)
    assert st.setpoints == 1000
    assert math.isclose(st.pose_age_p99_ms(), 10.0)


def test_overruns_in_row_reset_by_a_good_period() -> None:
    st = LoopStats()
    st.tick(0.0, 1.0, 0.0, sent=False)
    st.overrun()
    st.tick(0.1, 1.0, 0.0, sent=False)
    st.overrun()
    st.tick(0.2, 1.0, 0.0, sent=False)
    assert st.overruns == 2 and st.overruns_in_row == 2
    st.tick(0.22, 1.0, 0.0, sent=False)
    assert st.overruns_in_row == 0 and st.overruns == 2
    assert st.setpoints == 0 and math.isnan(st.pose_age_p99_ms())
