# expect: training.method
training: {method: hierarchical-q}
