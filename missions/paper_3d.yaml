# yaml-language-server: $schema=./mission.schema.json
# The paper's 3D case study (§5.2; stt_offboard/sim/scenarios.py::paper_case_3d):
# S = B([1,1,1], 1), T = B([8,8,8], 1), t_c = 16 s, five moving balls crossing the diagonal,
# a geofence 1.5 m round the arena [0,9]^3 (home, (0,0,0), must be inside it with room for the tube: the vehicle takes off there). Written in ENU so that z = 1..8 are metres above home
# (the simulator's frame would make this mission descend). Converted to PX4 local NED on load.
# The random walk (id 5) keeps its law, seed and box, but its realisation is drawn in NED, so it
# is not the simulator's track point for point.
name: paper_3d
frame: enu
vehicle:
  profile: quad_3d
takeoff:
  altitude_m: 1.5       # inside S (z 0-2 m); home (0,0) is 1.41 m from S's centre: a transit is flown
legs:
  - name: diagonal
    start: {centre_m: [1.0, 1.0, 1.0], radius_m: 1.0}
    target: {centre_m: [8.0, 8.0, 8.0], radius_m: 1.0}
    t_c_s: 16.0
    stay_s: 2.0
after_last_leg: land
geofence:
  lo_m: [-1.5, -1.5, 0.0]
  hi_m: [10.5, 10.5, 10.5]
  action: hold
obstacles:
  # time: s since the leg's clock started
  virtual:
    # head-on along the diagonal, slightly off it: meets the nominal centre at t ~ 5 s
    - {id: 1, kind: constant_velocity, radius_m: 0.6, start_m: [7.04, 6.84, 6.69],
       velocity_mps: [-0.45, -0.45, -0.40]}
    # crosses the diagonal at right angles at (3.4, 3.4, 3.4), t ~ 3 s
    - {id: 2, kind: bounce, radius_m: 0.8, start_m: [1.88, 4.88, 3.38],
       velocity_mps: [0.5, -0.5, 0.0], box_min_m: [0.0, 0.0, 0.0], box_max_m: [9.0, 9.0, 9.0]}
    # orbits (0.45 m/s, omega = 0.5 rad/s) in a plane normal to the diagonal; crosses it at t ~ 9 s
    - {id: 3, kind: circle, radius_m: 0.6, centre_m: [7.2963961030678925, 6.023603896932108, 6.66],
       orbit_radius_m: 0.9, period_s: 12.566370614359172, phase_rad: -1.3584073464102069,
       axis1: [0.7071067811865475, -0.7071067811865475, 0.0],
       axis2: [0.4082482904638631, 0.4082482904638631, -0.8164965809277261]}
    # breathes (0.25-0.75 m) on the diagonal 2.5 m from the start
    - {id: 4, kind: constant_velocity, radius_m: 0.5, start_m: [2.6, 2.4, 2.5],
       velocity_mps: [0.0, 0.0, 0.0], radius_amplitude_m: 0.25, radius_rate_rad_s: 0.8}
    - {id: 5, kind: random_walk, radius_m: 0.5, start_m: [6.8, 4.8, 6.0], speed_max_mps: 1.0,
       box_min_m: [0.0, 0.0, 0.0], box_max_m: [9.0, 9.0, 9.0], accel_std_mps2: 0.6, seed: 11,
       horizon_s: 40.0}
log:
  dir: logs/paper_3d
