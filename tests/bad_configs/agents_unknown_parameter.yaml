# expect: agents[0].rewards.picked_up_food
agents:
  - {name: food, senses: [i, f], rewards: {picked_up_food: r9}}
