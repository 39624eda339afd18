# expect: 5: legs[0].target.radius_m: a boolean where a number is expected, got True
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: true}
    t_c_s: 16
