# expect: rewards.r7
# an unused parameter is stored with the config too: it must be a number
rewards: {r7: 2001-12-14}
