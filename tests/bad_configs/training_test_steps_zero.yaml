# expect: training.test_steps
# the test phase is always asked for
training: {test_steps: 0}
