# expect: agents[1].senses
agents:
  - {name: food, senses: [i, f], rewards: {picked_up_food: 1}}
  - {name: odd, senses: [q]}
