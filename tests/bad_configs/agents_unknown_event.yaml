# expect: agents[0].rewards
agents:
  - {name: food, senses: [i, f], rewards: {ate_food: 1}}
