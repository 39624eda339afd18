# expect: 7: log.dir: must be a relative path without '..', got '/etc'
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
log: {dir: /etc}
