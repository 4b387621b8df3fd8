# Loihi 2 hardware profile. Sources: Intel, "Taking Neuromorphic Computing to the Next Level with
# Loihi 2" (technology brief, 2021; "the Loihi 2 brief" below); Orchard et al. 2021, "Efficient
# neuromorphic signal processing with Loihi 2" (IEEE SiPS); Lava's bit-accurate LIF model
# (lava-nc/lava, src/lava/proc/lif/models.py, PyLifModelBitAcc). Where Intel publishes no per-core
# figure the value says so and what is assumed. docs/cost.md lists the differences from Loihi 1.
name: loihi2
description: Intel Loihi 2 (its LIF neurons run with the Loihi 1 compartment model; see docs/cost.md)
chip:
  cores: 128                 # the Loihi 2 brief: 128 neuron cores (6 embedded x86 cores beside them)
board:
  max_chips: 8               # a Kapoho Point board: 8 Loihi 2 chips (Intel)
core:
  compartments: 8192         # derived: the brief's "up to 1 million neurons" a chip over 128 cores
  input_axons: 8192          # not published per core; assumed to scale with the compartments (2x Loihi 1)
  output_axons: 8192         # not published per core; assumed as input_axons
  synapse_words: 16384       # 128 KB of core memory for synapses (assumed: the brief's core SRAM is
  word_bits: 64              # flexibly shared between synapses and neuron state; Loihi 1's 128 KB kept)
  compartment_configs: 32    # not published; Loihi 1's kept
  threshold_configs: 16
  synapse_configs: 16
  trace_configs: 3
synapse_cost:                # Loihi 1's layout (Loihi 2 compresses synapse lists further: not modelled)
  chunk_weights: 64
  weight_bits: 8
  header_bits: 10
formats:                     # Lava's bit-accurate LIF: du, dv 12 bit; bias mantissa 13 bit signed, exponent
  decay_bits: 12             # 0..7; vth 17 bit shifted left by 6; u and v 24 bit (wrap at 2^23)
  weight_mantissa: 127       # 8-bit signed weights (Loihi 2 allows up to 9 bits: not used)
  weight_exp: [-6, 7]
  vth_mantissa_bits: 17
  vth_exp: 6
  bias_mantissa_bits: 13
  bias_exp_max: 7
  accumulator_bits: 21
  state_bits: 23
  refractory_max: 63
learning:                    # Loihi 1's learning epochs kept (Loihi 2's three-factor rules are not used)
  trace_every: 2
  weight_every: 4
  error_scale: 100
  error_clip: 127
  trace_max: 127
io:
  input_rate: 500
  decode_pairs: 10
mesh:
  cores_per_tile: 1          # the 128 cores on an 8 x 16 mesh, one core a router (as reported of the chip:
  tiles_x: 16                # "128 neuron cores in a two-dimensional 8 x 16 mesh"); chips of a board in a row
  tiles_y: 8
# Energy (pJ), time (ns) and power (mW) of each event. Intel publishes no per-operation energy or time
# for Loihi 2; each value below says what it assumes. "Davies Table 2": Davies et al. 2018, IEEE Micro
# 38(1), Table 2 (Loihi 1, 14 nm).
cost:
  synop_energy: {value: 23.6, source: "assumed equal to Loihi 1's (Davies Table 2; not published for Loihi 2), an upper bound: Intel 4 is a smaller process"}
  synop_time: {value: 3.5, source: "assumed equal to Loihi 1's (Davies Table 2; not published for Loihi 2); the Loihi 2 brief claims up to 10x faster spike processing"}
  update_active_energy: {value: 81.0, source: "assumed equal to Loihi 1's (Davies Table 2; not published for Loihi 2)"}
  update_idle_energy: {value: 52.0, source: "assumed equal to Loihi 1's (Davies Table 2; not published for Loihi 2)"}
  update_active_time: {value: 8.4, source: "assumed equal to Loihi 1's (Davies Table 2; not published for Loihi 2)"}
  update_idle_time: {value: 5.3, source: "assumed equal to Loihi 1's (Davies Table 2; not published for Loihi 2)"}
  spike_energy: {value: 1.7, source: "assumed equal to Loihi 1's within-tile spike energy (Davies Table 2; not published for Loihi 2)"}
  spike_time: {value: 2.1, source: "assumed equal to Loihi 1's (Davies Table 2; not published for Loihi 2)"}
  hop_x_energy: {value: 3.0, source: "assumed equal to Loihi 1's east-west hop (Davies Table 2; not published for Loihi 2)"}
  hop_y_energy: {value: 4.0, source: "assumed equal to Loihi 1's north-south hop (Davies Table 2; not published for Loihi 2)"}
  hop_x_time: {value: 4.1, source: "assumed equal to Loihi 1's (Davies Table 2; not published for Loihi 2)"}
  hop_y_time: {value: 6.5, source: "assumed equal to Loihi 1's (Davies Table 2; not published for Loihi 2)"}
  learn_energy: {value: 120.0, source: "assumed equal to Loihi 1's synaptic update (Davies Table 2; not published for Loihi 2)"}
  learn_time: {value: 6.1, source: "assumed equal to Loihi 1's (Davies Table 2; not published for Loihi 2)"}
  barrier_time_one_tile: {value: 113.0, source: "assumed equal to Loihi 1's one-tile barrier (Davies Table 2; not published for Loihi 2)"}
  barrier_time_all_tiles: {value: 465.0, source: "assumed equal to Loihi 1's whole-chip barrier (Davies Table 2; not published for Loihi 2)"}
  barrier_energy: {value: 0.0, source: "assumed equal to Loihi 1's: 0 (not published; in the static power)"}
  static_power: {value: 29.0, source: "assumed equal to Loihi 1's idle power (Blouw et al. 2019, Table 1: 0.029 W; not published per Loihi 2 chip)"}
  io_message_energy: {value: 293000.0, source: "assumed equal to Loihi 1's, which is fitted in bench/bench_cost.py on the keyword spotter of Blouw et al. 2019, arXiv:1812.01739, Table 1: 0.27 mJ (dynamic) an inference at 10 steps each (27 uJ a step), less the chip's counted dynamic energy a step, over its host items a step (injected spikes and readout values, charged alike: one measurement cannot separate them); tested out of sample on the founding paper's arm (docs/cost.md)"}
  io_message_time: {value: 3000.0, source: "assumed equal to Loihi 1's, which is fitted in bench/bench_cost.py on the keyword spotter of Blouw et al. 2019, arXiv:1812.01739, Table 1: 296 inferences/s at 10 steps each (337.8 us a step), less the chip's counted time a step, over its host items a step (injected spikes and readout values, charged alike: one measurement cannot separate them); tested out of sample on the founding paper's arm (docs/cost.md)"}
  io_spike_energy: {value: 293000.0, source: "assumed equal to Loihi 1's, which is fitted in bench/bench_cost.py on the keyword spotter of Blouw et al. 2019, arXiv:1812.01739, Table 1: 0.27 mJ (dynamic) an inference at 10 steps each (27 uJ a step), less the chip's counted dynamic energy a step, over its host items a step (injected spikes and readout values, charged alike: one measurement cannot separate them); tested out of sample on the founding paper's arm (docs/cost.md)"}
  io_spike_time: {value: 3000.0, source: "assumed equal to Loihi 1's, which is fitted in bench/bench_cost.py on the keyword spotter of Blouw et al. 2019, arXiv:1812.01739, Table 1: 296 inferences/s at 10 steps each (337.8 us a step), less the chip's counted time a step, over its host items a step (injected spikes and readout values, charged alike: one measurement cannot separate them); tested out of sample on the founding paper's arm (docs/cost.md)"}
