# The paper's ideal law from ground truth (nspec/robots/rover.py, law: paper), no
# network: it orbits a target inside the turning circle. rover_ideal.yaml's
# turning_circle law is measured against it (README.md).
nspec: 1
name: rover_ideal_paper
dt: 0.001
seed: 0
robot:
  mjcf: rover.xml
  substeps: 2
  task: {type: rover_target, reach_distance: 0.2, min_distance: 1.0, max_distance: 2.5}
  controller: {type: ideal_rover, k_a: 1.0, k_p: 10.0}
  sensors:
    cams: {cameras: [front, left, back, right], size: [32, 32]}
