# expect: agents[0].senses
agents:
  - {name: food, rewards: {picked_up_food: 1}}
