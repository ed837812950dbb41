# expect: optuna.objectives[1]
kind: optuna
optuna: {objectives: [F, -food]}
