# expect: grid.seed
# the seed is the sweep's: replicates vary it
grid: {seed: [1, 2]}
