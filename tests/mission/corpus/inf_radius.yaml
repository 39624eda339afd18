# expect: 4: legs[0].start.radius_m: input should be a finite number, got inf
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: .inf}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
