# expect: 9: obstacles.virtual[0].id: less than or equal to 65535
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
obstacles:
  virtual:
    - {id: 123456789012345678901234567890, kind: circle, radius_m: 0.5, centre_m: [4, 4, 4], orbit_radius_m: 1, period_s: 5}
