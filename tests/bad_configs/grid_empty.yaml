# expect: grid
grid: {}
