# expect: agents
agents: []
