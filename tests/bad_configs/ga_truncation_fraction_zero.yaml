# expect: ga.truncation_fraction
kind: ga
ga: {selection: truncation, truncation_fraction: 0}
