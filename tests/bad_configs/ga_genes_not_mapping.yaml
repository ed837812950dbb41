# expect: ga.genes
kind: ga
ga: {genes: [r1, r3]}
