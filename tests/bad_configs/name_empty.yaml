# expect: name
name: ''
grid: {rewards.r1: [0.3, 0.7]}
