# expect: yaml_python_tag.yaml
world: !!python/object/apply:os.system ['true']
