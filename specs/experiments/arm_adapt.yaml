# Adaptive control with specs/examples/arm_adapt.yaml: does PES learn an unknown force,
# and how do the learning rate and the number of neurons change that?
#
# The MuJoCo arm task does not exist yet, so the built-in host_adapt task stands in:
# it drives the 12-D arm state along a smooth trajectory, applies a synthetic unknown
# force f(state) (6-D) and feeds back error = u_adapt - f. kappa = 0 is the no-learning
# baseline (rmse_end stays at f_rms). Swap the task for the robot's when it lands.
nspec_experiment: 1
name: arm_adapt
spec: ../examples/arm_adapt.yaml
duration: 8.0
seeds: [0, 1]
targets: [cpu]
task: {type: host_adapt, state: state, error: ctrl_error, output: u_adapt, amplitude: 0.5, period: 2.0, window: 1.0}
grid:
  params.kappa: [0.0, 1.0e-3, 1.0e-2, 5.0e-2]
  ensembles.adapt.n_neurons: [500, 1000]
metrics:
  rmse_start: {task: rmse_start}
  rmse_end: {task: rmse_end}
  improvement: {task: improvement}
  f_rms: {task: f_rms}
  build_s: {timing: build_s}
  us_per_step: {timing: us_per_step}
