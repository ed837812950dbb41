# expect: grid.world.size[1]
grid: {world.size: [8, -1]}
