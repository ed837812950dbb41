# expect: replicates
replicates: 0
grid: {rewards.r1: [0.3, 0.7]}
