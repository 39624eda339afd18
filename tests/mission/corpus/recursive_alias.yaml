# expect: 7: loop[1]: recursive alias
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
loop: &loop [1, *loop]
