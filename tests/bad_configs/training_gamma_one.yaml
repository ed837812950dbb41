# expect: training.gamma
training: {gamma: 1.0}
