# expect: 6: legs[0].t_c_s: input should be greater than 0, got -16
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: -16
