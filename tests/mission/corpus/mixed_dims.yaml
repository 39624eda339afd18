# expect: 5: legs[0].target.centre_m: has 2 components but legs[0].start.centre_m has 3
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8], radius_m: 1}
    t_c_s: 16
