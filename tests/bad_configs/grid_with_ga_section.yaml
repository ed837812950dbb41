# expect: ga
ga: {population: 4}
grid: {rewards.r1: [0.3, 0.7]}
