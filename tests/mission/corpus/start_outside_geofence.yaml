# expect: 4: legs[0].start.centre_m: start centre outside the geofence
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
geofence: {lo_m: [2, 0, 0], hi_m: [9, 9, 9]}
