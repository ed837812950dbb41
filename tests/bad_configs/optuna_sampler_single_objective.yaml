# expect: optuna.sampler
kind: optuna
optuna: {sampler: cmaes, objectives: [F, -P]}
