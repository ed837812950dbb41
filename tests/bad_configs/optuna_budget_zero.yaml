# expect: optuna.budget
kind: optuna
optuna: {budget: 0}
