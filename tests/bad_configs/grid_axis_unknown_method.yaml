# expect: grid.training.method[1]
grid: {training.method: [w-learning, q-learning]}
