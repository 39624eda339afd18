# expect: 2: (top level): expected a mapping of mission keys at the top level
- name: corpus
- legs: []
