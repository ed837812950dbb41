# expect: optuna.batch
kind: optuna
optuna: {batch: 0}
