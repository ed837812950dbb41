# expect: kind
kind: random-search
grid: {rewards.r1: [0.3, 0.7]}
