# expect: 9: obstacles.virtual[0].kind: got 'teleport'
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
obstacles:
  virtual:
    - {id: 1, kind: teleport, radius_m: 0.5}
