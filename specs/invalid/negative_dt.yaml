# expect: NS114 line 4
nspec: 1
name: dt
dt: -0.001
