# expect: grid.rewards.r1
grid: {rewards.r1: [0.1, 0.1]}
