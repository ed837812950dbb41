# expect: ga
kind: optuna
ga: {population: 8}
