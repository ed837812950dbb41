# expect: ga.mut_prob
kind: ga
ga: {mut_prob: -0.1}
