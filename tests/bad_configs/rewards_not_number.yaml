# expect: rewards.r1
rewards: {r1: lots}
