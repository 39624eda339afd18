# expect: 1: (top level): empty file
