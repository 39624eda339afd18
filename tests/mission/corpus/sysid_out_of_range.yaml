# expect: 7: connection.sysid: less than or equal to 255, got 256
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
connection: {sysid: 256}
