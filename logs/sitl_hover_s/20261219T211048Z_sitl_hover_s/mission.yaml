# yaml-language-server: $schema=./mission.schema.json
# PX4 SITL (SIH quadrotor, headless): the first mission to fly against the real autopilot.
# python3 sitl/fly_sitl.py missions/sitl_hover_s.yaml   (or stt-offboard sim ... against the fake)
#
# * SIH boots at PX4's local origin (0, 0, 0) NED; the app takes off to takeoff.altitude_m
#   (it writes MIS_TAKEOFF_ALT itself), so S is centred on the hover point 3 m above home and
#   no transit is flown before the leg.
# * Profile first_flight (core/profiles.py): centre speed <= 0.6 m/s, accelerations <= 2 m/s^2.
#   SIH's linear drag (SIH_KDV 1 N/(m/s) on 1 kg: -1.0 v m/s^2) costs at most 0.6 m/s^2 at
#   that speed, well inside the 2 m/s^2 the funnel may command; its hover-thrust error makes
#   a = 0 climb ~0.8 m in 3 s, which the funnel's z axis absorbs.
# * 5 m east, 3 m north in t_c = 25 s: 0.23 m/s on average, half what the profile allows.
# * Geofence: 1.5 m outside S and T on every side (the loader needs >= 1.2 m).
# * Two slow virtual obstacles (the app evaluates them; nothing to publish) cross the line
#   near the middle of the leg.
name: sitl_hover_s
frame: enu
vehicle:
  profile: first_flight
takeoff:
  altitude_m: 3.0
  timeout_s: 40.0
legs:
  - name: east_north
    start: {centre_m: [0.0, 0.0, 3.0], radius_m: 1.0}
    target: {centre_m: [5.0, 3.0, 3.0], radius_m: 1.0}
    t_c_s: 25.0
    stay_s: 5.0
    start_late_margin_s: 20.0
after_last_leg: land
geofence:
  lo_m: [-1.5, -1.5, 1.5]
  hi_m: [6.5, 4.5, 4.5]
  action: hold
obstacles:
  # time: s since the leg's clock started
  virtual:
    # drifts south across the line, at (2.2, 1.5) near t = 12 s
    - {id: 1, kind: constant_velocity, radius_m: 0.3, start_m: [2.2, 3.3, 3.0],
       velocity_mps: [0.0, -0.15, 0.0]}
    # drifts north-west across the line, at (3.4, 2.0) near t = 14 s
    - {id: 2, kind: constant_velocity, radius_m: 0.3, start_m: [4.8, -0.1, 3.0],
       velocity_mps: [-0.1, 0.15, 0.0]}
expected_params:
  values: {COM_OF_LOSS_T: 1.0, COM_OBL_RC_ACT: 5, COM_RC_IN_MODE: 4, COM_RCL_EXCEPT: 4}
log:
  dir: logs/sitl_hover_s
