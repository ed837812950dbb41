# expect: yaml_syntax.yaml
world: {size: 8
training: {q_steps: 10}
