# A short one-leg mission for the end-to-end tests (tests/runtime): takeoff to 1.5 m, one 3 m
# leg east in t_c = 6 s, no obstacles, no stay, land. S is centred on the takeoff point, so no
# transit is flown; a nominal run on the fast clock takes ~15 s of virtual time.
name: short
frame: enu
vehicle:
  profile: quad_3d
takeoff:
  altitude_m: 1.5
legs:
  - name: east
    start: {centre_m: [0.0, 0.0, 1.5], radius_m: 1.0}
    target: {centre_m: [3.0, 0.0, 1.5], radius_m: 1.0}
    t_c_s: 6.0
    stay_s: 0.0
after_last_leg: land
log:
  dir: logs/short
