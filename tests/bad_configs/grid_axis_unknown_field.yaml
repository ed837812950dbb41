# expect: grid.world.sise
grid: {world.sise: [8, 10]}
