# expect: world.size
world: {size: -5}
