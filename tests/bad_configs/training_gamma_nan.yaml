# expect: training.gamma
training: {gamma: .nan}
