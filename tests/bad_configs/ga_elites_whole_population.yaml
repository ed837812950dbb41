# expect: ga.elites
kind: ga
ga: {population: 4, elites: 4}
