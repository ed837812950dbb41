# expect: fitness.c_x
fitness: {c_f: 1, c_x: 2}
