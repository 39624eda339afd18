# expect: 5: legs[0].target.centre_m: target not clear at t_c = 16 s: obstacle id 1
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
obstacles:
  virtual:
    - {id: 1, kind: constant_velocity, radius_m: 0.5, start_m: [8, 8, 8], velocity_mps: [0, 0, 0]}
