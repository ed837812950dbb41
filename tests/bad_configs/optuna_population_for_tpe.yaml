# expect: optuna.population
kind: optuna
optuna: {sampler: tpe, population: 20}
