# expect: 4: legs[0].start.radius_m: paper assumption fails: rho_max_m = 0.9 exceeds min(d_S, d_T) = 0.1
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 0.1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
