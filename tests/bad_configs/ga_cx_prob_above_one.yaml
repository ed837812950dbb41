# expect: ga.cx_prob
kind: ga
ga: {cx_prob: 1.5}
