# expect: NS109 line 5
nspec: 1
name: tagged
params:
  k: !!python/object/apply:os.system ["echo pwned"]
