# Loihi 1 hardware profile: core limits and number formats as Davies et al. 2018 (IEEE Micro) and NengoLoihi's emulator give them.
# A spec selects a profile under `targets: loihi: profile:` by name (a file in
# this folder) or by a path relative to the spec; a user file has these keys.
name: loihi1
description: Intel Loihi 1 (as modelled by NengoLoihi's emulator)
chip:
  cores: 128
board:
  max_chips: 32              # a Nahuku board
core:
  compartments: 1024
  input_axons: 4096
  output_axons: 4096
  synapse_words: 16384       # words of synapse memory
  word_bits: 64
  compartment_configs: 32
  threshold_configs: 16
  synapse_configs: 16
  trace_configs: 3
synapse_cost:                # a chunk of <= chunk_weights weights costs n*weight_bits + header_bits,
  chunk_weights: 64          # rounded up to whole words; a sparse chunk adds index bits per weight
  weight_bits: 8
  header_bits: 10
formats:
  decay_bits: 12             # u, v decay as x * (4096 - d) / 4096
  weight_mantissa: 127       # 8-bit signed mantissa after the shared 2x step
  weight_exp: [-6, 7]        # the accumulator gets w * 2^(7 + exp)
  vth_mantissa_bits: 17
  vth_exp: 6
  bias_mantissa_bits: 13     # signed
  bias_exp_max: 7
  accumulator_bits: 21       # input accumulator wraps into [-2^21, 2^21)
  state_bits: 23             # u, u + bias and v wrap into [-2^23, 2^23)
  refractory_max: 63
learning:
  trace_every: 2             # pre traces updated every 2 steps
  weight_every: 4            # weights every 4 steps (a learning epoch)
  error_scale: 100           # errors x100, rounded, clipped to +-error_clip
  error_clip: 127
  trace_max: 127             # 7-bit traces
io:
  input_rate: 500            # on/off host inputs fire at input_rate * (1 +- x) Hz (at dt = 1 ms)
  decode_pairs: 10           # on/off decode-neuron pairs a dimension
mesh:                        # where cores sit, for mesh hops (x: east-west, y: north-south)
  cores_per_tile: 4          # Davies et al. 2018: 128 cores, four to a tile (32 tiles)
  tiles_x: 8                 # assumed 8 x 4 tiles: the paper's figures give the tile count, not
  tiles_y: 4                 # the aspect; chips of a board are taken to sit in one row
# Energy (pJ), time (ns) and power (mW) of each event, with the source of every value. "Davies Table 2" is
# Davies et al. 2018, "Loihi: a neuromorphic manycore processor with on-chip learning", IEEE Micro
# 38(1), Table 2 (pre-silicon figures at 0.75 V). An assumption says so and why.
cost:
  synop_energy: {value: 23.6, source: "Davies Table 2: energy per synaptic spike op (min)"}
  synop_time: {value: 3.5, source: "Davies Table 2: time per synaptic spike op (max)"}
  update_active_energy: {value: 81.0, source: "Davies Table 2: energy per neuron update (active)"}
  update_idle_energy: {value: 52.0, source: "Davies Table 2: energy per neuron update (inactive)"}
  update_active_time: {value: 8.4, source: "Davies Table 2: time per neuron update (active)"}
  update_idle_time: {value: 5.3, source: "Davies Table 2: time per neuron update (inactive)"}
  spike_energy: {value: 1.7, source: "Davies Table 2: within-tile spike energy (charged once per spike message)"}
  spike_time: {value: 2.1, source: "Davies Table 2: within-tile spike latency"}
  hop_x_energy: {value: 3.0, source: "Davies Table 2: energy per tile hop, east-west"}
  hop_y_energy: {value: 4.0, source: "Davies Table 2: energy per tile hop, north-south (some re-tabulations print 4.2)"}
  hop_x_time: {value: 4.1, source: "Davies Table 2: latency per tile hop, east-west"}
  hop_y_time: {value: 6.5, source: "Davies Table 2: latency per tile hop, north-south"}
  learn_energy: {value: 120.0, source: "Davies Table 2: energy per synaptic update (pairwise STDP); PES charged the same"}
  learn_time: {value: 6.1, source: "Davies Table 2: time per synaptic update (pairwise STDP)"}
  barrier_time_one_tile: {value: 113.0, source: "Davies Table 2: mesh-wide barrier sync time, 1 tile"}
  barrier_time_all_tiles: {value: 465.0, source: "Davies Table 2: mesh-wide barrier sync time, 32 tiles (linear in tiles between)"}
  barrier_energy: {value: 0.0, source: "not published; assumed 0 (the barrier's energy is in the static power)"}
  static_power: {value: 29.0, source: "Blouw et al. 2019, arXiv:1812.01739, Table 1: Loihi idle power 0.029 W (the chip that ran the keyword spotter)"}
  io_message_energy: {value: 293000.0, source: "fitted in bench/bench_cost.py on the keyword spotter of Blouw et al. 2019, arXiv:1812.01739, Table 1: 0.27 mJ (dynamic) an inference at 10 steps each (27 uJ a step), less the chip's counted dynamic energy a step, over its host items a step (injected spikes and readout values, charged alike: one measurement cannot separate them); tested out of sample on the founding paper's arm (docs/cost.md)"}
  io_message_time: {value: 3000.0, source: "fitted in bench/bench_cost.py on the keyword spotter of Blouw et al. 2019, arXiv:1812.01739, Table 1: 296 inferences/s at 10 steps each (337.8 us a step), less the chip's counted time a step, over its host items a step (injected spikes and readout values, charged alike: one measurement cannot separate them); tested out of sample on the founding paper's arm (docs/cost.md)"}
  io_spike_energy: {value: 293000.0, source: "fitted in bench/bench_cost.py on the keyword spotter of Blouw et al. 2019, arXiv:1812.01739, Table 1: 0.27 mJ (dynamic) an inference at 10 steps each (27 uJ a step), less the chip's counted dynamic energy a step, over its host items a step (injected spikes and readout values, charged alike: one measurement cannot separate them); tested out of sample on the founding paper's arm (docs/cost.md)"}
  io_spike_time: {value: 3000.0, source: "fitted in bench/bench_cost.py on the keyword spotter of Blouw et al. 2019, arXiv:1812.01739, Table 1: 296 inferences/s at 10 steps each (337.8 us a step), less the chip's counted time a step, over its host items a step (injected spikes and readout values, charged alike: one measurement cannot separate them); tested out of sample on the founding paper's arm (docs/cost.md)"}
