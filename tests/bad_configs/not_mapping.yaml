# expect: not_mapping.yaml
- world: {size: 8}
- grid: {rewards.r1: [0.3]}
