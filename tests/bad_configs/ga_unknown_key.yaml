# expect: ga.populaton
kind: ga
ga: {populaton: 8}
