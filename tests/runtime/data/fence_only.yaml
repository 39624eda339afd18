# Tube-exit and geofence end-to-end tests (tests/runtime/test_e2e_failsafes.py): the weak
# first_flight profile (it can push down at most 1.0 m/s^2) flown on a fake whose
# hover-thrust estimate is far too high (SimOptions.hover_thrust_error), so in OFFBOARD the
# vehicle climbs out of the tube whatever the funnel asks. The geofence's ceiling is the
# closest the loader allows (1.2 m above the flight level). tube_exit fires first here;
# Here tube_exit is disabled in effect (threshold 5 m) so that the geofence fires.
name: fence_only
frame: enu
vehicle:
  profile: first_flight
takeoff:
  altitude_m: 1.5
legs:
  - name: east
    start: {centre_m: [0.0, 0.0, 1.5], radius_m: 1.0}
    target: {centre_m: [2.5, 0.0, 1.5], radius_m: 1.0}
    t_c_s: 10.0
    stay_s: 0.0
after_last_leg: land
geofence:
  lo_m: [-1.5, -1.5, 0.2]
  hi_m: [4.0, 1.5, 2.7]
  action: land
failsafe:
  tube_exit: {action: hold, threshold: 5.0}
log:
  dir: logs/fence_only
