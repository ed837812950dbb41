# expect: world.food_regrows
world: {food_regrows: sometimes}
