# expect: world.sise
world: {size: 8, sise: 3}
