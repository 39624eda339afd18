# expect: 4: legs[0].target: required key missing
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    t_c_s: 16
