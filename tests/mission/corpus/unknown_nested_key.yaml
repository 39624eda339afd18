# expect: 8: failsafe.link_loss.delay_s: unknown key, got 2; allowed: action, threshold
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
failsafe:
  link_loss: {action: land, threshold: 1, delay_s: 2}
