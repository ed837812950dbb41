# expect: world.run_steps
world: {run_steps: 0, food_regrows: false}
