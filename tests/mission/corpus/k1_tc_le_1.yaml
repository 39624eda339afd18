# expect: 6: legs[0].t_c_s: paper assumption fails: k1*t_c = 0.2*4.5 = 0.9 must be > 1
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 4.5
vehicle: {drag_per_s: 0, overrides: {tube: {centre_speed_max_mps: 5}}}
