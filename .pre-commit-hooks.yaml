- id: nspec-validate
  name: nspec validate
  description: Check nspec spec and experiment files and report every problem with its location.
  entry: nspec validate
  language: python
  files: \.ya?ml$
  types: [yaml]
- id: nspec-lint
  name: nspec lint
  description: Predict decoding error and find dead ends and other trouble in nspec specs (experiment files are validated).
  entry: nspec lint
  language: python
  files: \.ya?ml$
  types: [yaml]
