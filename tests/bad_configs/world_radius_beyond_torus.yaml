# expect: world.radius
# a radius over size // 2 would see round the torus
world: {size: 8, radius: 5}
