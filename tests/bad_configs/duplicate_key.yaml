# expect: world.size
world:
  size: 8
  size: 9
