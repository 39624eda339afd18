# expect: 7: geofence: lo_m must be < hi_m on every axis
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
geofence: {lo_m: [9, 9, 9], hi_m: [0, 0, 0]}
