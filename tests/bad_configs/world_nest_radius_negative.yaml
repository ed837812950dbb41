# expect: world.nest_radius
world: {nest_radius: -2}
