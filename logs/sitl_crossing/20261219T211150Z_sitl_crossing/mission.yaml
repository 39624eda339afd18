# yaml-language-server: $schema=./mission.schema.json
# PX4 SITL (SIH quadrotor): 12 m north at 4 m through moving obstacles, then back-and-forth
# traffic published on the obstacle link.
# python3 sitl/fly_sitl.py missions/sitl_crossing.yaml [--publish-obstacles]
#
# * SIH boots at (0, 0, 0) NED; S is the hover point 4 m above home after takeoff.
# * Profile quad_3d (centre speed <= 2 m/s): 12 m in t_c = 24 s is 0.5 m/s on average, so
#   SIH's drag (-1.0 v m/s^2) stays under ~1 m/s^2 of the 3.5-4 m/s^2 the funnel may command.
# * virtual obstacles (the app evaluates them, time = s since the leg started) cross the line;
# * the simulated one bounces east-west across the middle of the leg for ever: the fake PX4
#   publishes it in `stt-offboard sim` (time = s since its boot), sitl/publish_obstacles.py
#   (or fly_sitl.py --publish-obstacles) in SITL (time = s since the publisher started). Its
#   motion does not depend on when the leg starts, only its phase does.
name: sitl_crossing
frame: enu
vehicle:
  profile: quad_3d
takeoff:
  altitude_m: 4.0
  timeout_s: 40.0
legs:
  - name: north
    start: {centre_m: [0.0, 0.0, 4.0], radius_m: 1.0}
    target: {centre_m: [0.0, 12.0, 4.0], radius_m: 1.0}
    t_c_s: 24.0
    stay_s: 4.0
    start_late_margin_s: 20.0
after_last_leg: land
geofence:
  lo_m: [-4.0, -2.5, 1.5]
  hi_m: [4.0, 14.5, 7.0]
  action: hold
obstacles:
  virtual:
    # walks west across the line, at (0, 4) near t = 8 s
    - {id: 1, kind: constant_velocity, radius_m: 0.5, start_m: [2.4, 4.0, 4.0],
       velocity_mps: [-0.3, 0.0, 0.0]}
    # orbits the line at y = 9, crossing it twice a lap
    - {id: 2, kind: circle, radius_m: 0.4, centre_m: [0.0, 9.0, 4.0], orbit_radius_m: 1.5,
       period_s: 16.0}
  simulated:
    # bounces east-west across the line at y = 6
    - {id: 3, kind: bounce, radius_m: 0.4, start_m: [-2.0, 6.0, 4.0],
       velocity_mps: [0.4, 0.0, 0.0], box_min_m: [-2.5, 6.0, 4.0], box_max_m: [2.5, 6.0, 4.0]}
  simulated_rate_hz: 20.0
expected_params:
  values: {COM_OF_LOSS_T: 1.0, COM_OBL_RC_ACT: 5, COM_RC_IN_MODE: 4, COM_RCL_EXCEPT: 4}
log:
  dir: logs/sitl_crossing
