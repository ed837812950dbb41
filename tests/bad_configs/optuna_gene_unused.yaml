# expect: optuna.genes.r9
kind: optuna
optuna: {genes: {r1: [0, 2], r9: [0, 1]}}
