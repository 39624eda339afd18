# Fake-PX4 scenario: a flight with link trouble. Times are seconds since the fake booted.
seed: 2
params: {COM_OBL_RC_ACT: 4}   # offboard loss -> Land
faults:
  - {at_s: 20, duration_s: 3, kind: packet_loss, percent: 30, direction: both}
  - {at_s: 25, duration_s: 2, kind: latency, ms: 200, direction: both}
  - {at_s: 30, duration_s: 1.5, kind: link_cut}
  - {at_s: 35, kind: position_jump, offset_m: [1.0, 0.0, 0.0]}
  - {at_s: 40, kind: pilot_mode_change}
