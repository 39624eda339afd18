# expect: 3: (top level): YAML syntax error: mapping values are not allowed
name: corpus
  legs: 3
