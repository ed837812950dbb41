# expect: training.q_step
training: {q_step: 1000}
