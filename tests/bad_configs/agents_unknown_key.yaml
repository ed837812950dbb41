# expect: agents[0].gain
agents:
  - {name: food, senses: [i, f], rewards: {picked_up_food: 1}, gain: 2}
