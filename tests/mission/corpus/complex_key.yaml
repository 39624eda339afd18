# expect: 7: (top level): a mapping key must be a plain scalar
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
? [a, b]
: 1
