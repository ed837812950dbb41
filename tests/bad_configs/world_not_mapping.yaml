# expect: world
world: [8, 3]
