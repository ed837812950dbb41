# expect: ga.genes.r9
kind: ga
ga: {genes: {r1: [0, 2], r9: [0, 1]}}
