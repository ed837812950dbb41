# expect: ga.genes.r1
kind: ga
ga: {genes: {r1: [2, 0], r3: [0, 2]}}
