# expect: grid.rewards.r9
# the paper's agents use r1 .. r6 only
grid: {rewards.r9: [0.1, 0.5]}
