# expect: 5: legs[0].target.radius_m: input should be greater than 0, got -0.5
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: -0.5}
    t_c_s: 16
