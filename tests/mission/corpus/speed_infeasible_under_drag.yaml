# expect: 7: vehicle.drag_per_s: speed plan infeasible under drag
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
vehicle: {profile: quad_3d, drag_per_s: 2.0}
