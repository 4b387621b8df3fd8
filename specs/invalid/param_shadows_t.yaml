# expect: NS220 line 4
nspec: 1
name: param_shadows_t
params: {t: 0.5}
inputs:
  u: {function: "sin(t)"}
