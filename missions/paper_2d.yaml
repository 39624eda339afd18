# yaml-language-server: $schema=./mission.schema.json
# The paper's 2D case study (§5.1; stt_offboard/sim/scenarios.py::paper_case_2d) flown by a quad
# at a fixed 2.5 m: S = B([1,1], 1), T = B([8,8], 1), t_c = 18 s, five obstacles of five laws
# crossing the diagonal, a geofence 1.5 m round the arena [0,9]^2 (horizontal; home must be inside it). ENU (x east, y north);
# converted to PX4 local NED (n, e) = (y, x) on load. The random walk (id 5) keeps its law and
# seed; its realisation is drawn in NED.
name: paper_2d
frame: enu
altitude_m: 2.5
vehicle:
  profile: quad_2d
takeoff:
  altitude_m: 2.5       # the flight altitude; home is 1.41 m from S's centre: a transit is flown
legs:
  - name: diagonal
    start: {centre_m: [1.0, 1.0], radius_m: 1.0}
    target: {centre_m: [8.0, 8.0], radius_m: 1.0}
    t_c_s: 18.0
    stay_s: 2.0
after_last_leg: land
geofence:
  lo_m: [-1.5, -1.5]
  hi_m: [10.5, 10.5]
obstacles:
  # time: s since the leg's clock started
  virtual:
    # head-on along the diagonal, slightly off it: meets the nominal centre at t ~ 5 s
    - {id: 1, kind: constant_velocity, radius_m: 0.5, start_m: [6.23, 5.93],
       velocity_mps: [-0.30, -0.28]}
    # crosses the diagonal at right angles at (3.4, 3.4), t ~ 3 s
    - {id: 2, kind: bounce, radius_m: 0.5, start_m: [2.31, 4.41], velocity_mps: [0.35, -0.35],
       box_min_m: [0.0, 0.0], box_max_m: [9.0, 9.0]}
    # orbits a point 1 m off the diagonal (omega = 0.4 rad/s); crosses it at t ~ 8 s
    - {id: 3, kind: circle, radius_m: 0.4, centre_m: [6.83, 5.43], orbit_radius_m: 1.0,
       period_s: 15.707963267948966, phase_rad: -0.8438055098076553}
    # sits on the diagonal at (5.8, 5.6) and breathes between 0.2 and 0.6 m
    - {id: 4, kind: constant_velocity, radius_m: 0.4, start_m: [5.84, 5.59], velocity_mps: [0.0, 0.0],
       radius_amplitude_m: 0.2, radius_rate_rad_s: 0.6, radius_phase_rad: -2.6292036732051036}
    - {id: 5, kind: random_walk, radius_m: 0.45, start_m: [5.0, 2.5], speed_max_mps: 0.45,
       box_min_m: [0.0, 0.0], box_max_m: [9.0, 9.0], accel_std_mps2: 0.3, seed: 7, horizon_s: 40.0}
log:
  dir: logs/paper_2d
