# expect: ga.selection
kind: ga
ga: {selection: roulette}
