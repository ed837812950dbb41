# expect: optuna.objective
kind: optuna
optuna: {objective: fitness, objectives: [F, -P]}
