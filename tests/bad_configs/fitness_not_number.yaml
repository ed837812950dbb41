# expect: fitness.c_p
fitness: {c_p: lots}
