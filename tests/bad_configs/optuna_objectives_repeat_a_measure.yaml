# expect: optuna.objectives
kind: optuna
optuna: {objectives: [P, -P]}
