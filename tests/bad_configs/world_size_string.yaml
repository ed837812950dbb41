# expect: world.size
world: {size: big}
