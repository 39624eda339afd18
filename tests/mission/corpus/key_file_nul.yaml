# expect: 8: connection.signing.key_file: a path may not contain a NUL character
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
connection:
  signing: {key_file: "key\0.bin"}
