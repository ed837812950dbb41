# expect: wrold
wrold: {size: 8}
