# expect: world.radius
world: {radius: -1}
