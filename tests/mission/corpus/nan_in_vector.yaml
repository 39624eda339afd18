# expect: 5: legs[0].target.centre_m[1]: input should be a finite number, got nan
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, .NaN, 8], radius_m: 1}
    t_c_s: 16
