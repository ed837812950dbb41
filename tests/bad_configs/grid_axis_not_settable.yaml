# expect: grid.agents.food
grid: {agents.food: [1, 2]}
