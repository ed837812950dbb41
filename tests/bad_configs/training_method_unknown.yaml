# expect: training.method
training: {method: lin-hierarchy}
