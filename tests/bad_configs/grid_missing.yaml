# expect: grid
kind: grid
world: {size: 8}
