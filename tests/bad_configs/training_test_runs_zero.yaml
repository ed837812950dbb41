# expect: training.test_runs
world: {run_steps: 100}
training: {test_runs: 0}
