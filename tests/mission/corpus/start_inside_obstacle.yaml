# expect: 4: legs[0].start.centre_m: paper assumption fails: start not clear
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
obstacles:
  virtual:
    - {id: 2, kind: circle, radius_m: 0.5, centre_m: [1, 1, 1], orbit_radius_m: 0.2, period_s: 4}
