# expect: world.food
# 4 x 4 = 16 cells: the nest and the robot need two free
world: {size: 4, food: 15}
