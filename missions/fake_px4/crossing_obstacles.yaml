# Fake-PX4 scenario: three balls crossing the path from home (0, 0) toward (8, 8) at 3 m
# altitude (local NED: z = -3). Run:  stt-offboard fake-px4 --scenario missions/fake_px4/crossing_obstacles.yaml
seed: 1
params: {COM_OBL_RC_ACT: 5}   # offboard loss -> Hold (recommended; stock 0 = Position)
obstacle_rate_hz: 20
obstacles:
  - {id: 1, kind: constant_velocity, radius_m: 0.5, start_m: [6.0, 0.0, -3.0],
     velocity_mps: [-0.3, 0.3, 0.0]}
  - {id: 2, kind: bounce, radius_m: 0.4, start_m: [3.0, 5.0, -3.0], velocity_mps: [0.0, -0.6, 0.0],
     box_min_m: [0.0, 0.0, -5.0], box_max_m: [9.0, 9.0, -1.0]}
  - {id: 3, kind: circle, radius_m: 0.3, centre_m: [5.0, 5.0, -3.0], orbit_radius_m: 1.5,
     period_s: 12, radius_amplitude_m: 0.1, radius_rate_rad_s: 0.5}
