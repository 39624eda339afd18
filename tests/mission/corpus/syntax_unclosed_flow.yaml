# expect: 5: (top level): YAML syntax error
name: corpus
legs: [
  {a: 1
