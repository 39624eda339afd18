# expect: 3: legs: input should be a valid list
name: corpus
legs: {start: 1}
