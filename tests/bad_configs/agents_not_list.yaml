# expect: agents
agents: {food: {senses: [i, f]}}
