# expect: optuna
# 600000 genomes x 2 replicates = 1.2 million jobs, over wcore.sweep.MAX_JOBS
kind: optuna
optuna: {budget: 600000}
replicates: 2
