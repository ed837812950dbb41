# expect: yaml_tab_indent.yaml
world:
	size: 8
