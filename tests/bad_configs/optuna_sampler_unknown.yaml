# expect: optuna.sampler
kind: optuna
optuna: {sampler: anneal}
