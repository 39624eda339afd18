# expect: 3: legs: list should have at least 1 item
name: corpus
legs: []
