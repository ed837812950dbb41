# expect: empty.yaml

