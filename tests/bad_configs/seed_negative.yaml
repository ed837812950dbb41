# expect: seed
seed: -1
