# expect: yaml_self_alias.yaml
grid: &g {rewards.r1: [*g]}
