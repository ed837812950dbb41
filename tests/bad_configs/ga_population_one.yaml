# expect: ga.population
kind: ga
ga: {population: 1, elites: 0}
