# expect: ga
# 10000 x 1000 = 10^7 evaluations, over wcore.sweep.MAX_JOBS
kind: ga
ga: {population: 10000, generations: 1000}
