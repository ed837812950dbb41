# expect: retries
retries: -1
grid: {rewards.r1: [0.3, 0.7]}
