# expect: training.q_steps
training: {q_steps: 1000.5}
