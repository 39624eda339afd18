# expect: 9: x: YAML tag !!python/object/apply:subprocess.call is not allowed
%TAG !p! tag:yaml.org,2002:python/
---
name: corpus
legs:
  - start: {centre_m: [1, 1, 1], radius_m: 1}
    target: {centre_m: [8, 8, 8], radius_m: 1}
    t_c_s: 16
x: !p!object/apply:subprocess.call [[sh, -c, id]]
