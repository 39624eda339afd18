"""A PX4 reboot restarts its clock: a LOCAL_POSITION_NED whose time_boot_ms went backwards
must still update the snapshot (freshness is the receive time); a filter that dropped
'older' stamps would drop every pose after a reboot, for good."""

from __future__ import annotations

from stt_offboard.link.events import LocalPosition
from stt_offboard.link.state import TelemetryTracker


def test_pose_after_a_reboot_with_a_smaller_time_boot_ms_is_taken() -> None:
    tr = TelemetryTracker()
    tr.apply(LocalPosition(10.0, 11_000, (1.0, 2.0, -1.5), (0.0, 0.0, 0.0)))
    tr.apply(LocalPosition(14.0, 2_050, (1.0, 2.0, 0.0), (0.0, 0.0, 0.0)))  # rebooted
    s = tr.state
    assert s.position_t_s == 14.0 and s.position_time_boot_ms == 2_050
    assert s.pos_ned_m == (1.0, 2.0, 0.0) and s.position_fresh(14.1, 0.2)
    assert tr.rejected == 0
