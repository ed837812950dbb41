# expect: grid.rewards.r1
grid: {rewards.r1: 0.5}
