"""Probes of a stack's hidden layers, ``of: net.layerN``: output, input (before the neuron), spikes (Hz).

ref, cpu and torch agree on them at test_ref.py's tolerance (its ``stack`` spec probes hidden layers of
every kind there). Here: what the checks refuse, and loihi, where a chip layer is its neurons' spikes: the
probe reads them on the chip, within a spike or two of the cpu's over a second (the chip's weights are
fixed point), and a probed signal the chip does not hold moves its layer to the host (NS440).
"""

from __future__ import annotations

import numpy as np
import pytest

import nspec
from nspec.diagnostics import NSpecError
from nspec.targets.loihi import chip as chips

SPEC = """\
nspec: 1
name: hidden
dt: 0.001
seed: 0
inputs:
  frame: {host: [8, 8, 3]}
layers:
  net:
    input: frame
    neuron: {type: loihi_spiking_relu}
    scale_firing_rates: 100
    stack:
      - {type: conv2d, filters: 4, kernel: 3, padding: same}
      - {type: avg_pool2d, pool: 2}
      - {type: conv2d, filters: 6, kernel: 2, strides: 2}
      - {type: flatten}
      - {type: dense, units: 16}
      - {type: dense, units: 2, neuron: null}
probes:
  net: {of: net}
  h2: {of: net.layer2, kind: spikes}
  h4: {of: "net.layer4[0:8]"}
"""
FRAME = np.random.default_rng(0).uniform(0, 1, (8, 8, 3))


def means(text: str, target: str, tmp_path) -> tuple[dict, object]:
    art = nspec.compile(nspec.loads(text, path=str(tmp_path / "s.yaml")), target)
    data = art.simulator().run(1.0, {"frame": FRAME})
    return {k: np.asarray(v).mean(0) for k, v in data.items() if k != "t"}, art


def test_loihi_reads_a_chip_layers_spikes_within_two_spikes_of_cpu(tmp_path):
    cpu, _ = means(SPEC, "cpu", tmp_path)
    chip, art = means(SPEC, "loihi", tmp_path)
    assert {"probe:h2", "probe:h4"} <= set(chips.get(art.graph).partition.chip_probes)
    assert cpu["h2"].shape == (24,) and cpu["h4"].shape == (8,) and cpu["h2"].max() > 5
    np.testing.assert_allclose(chip["h2"], cpu["h2"], rtol=0, atol=2.0)  # Hz over 1 s: two spikes
    np.testing.assert_allclose(chip["h4"], cpu["h4"], rtol=0, atol=2.0 / 100)  # two spikes, over the scale


def test_a_probed_signal_the_chip_does_not_hold_moves_its_layer_to_the_host(tmp_path):
    text = SPEC + "  h1: {of: net.layer1}\n"  # a pool: on the chip it is part of a synapse table
    cpu, _ = means(text, "cpu", tmp_path)
    chip, art = means(text, "loihi", tmp_path)
    notes = {d.path: d.message for d in art.log.warnings if d.code == "NS440"}
    assert "a probe of net.layer1 reads a layer without neurons" in notes["layers.net.stack[1]"]
    assert set(chips.get(art.graph).partition.chip_probes) == {"probe:h4"}  # layer 4 stays on the chip
    for k in ("h1", "h2"):  # the host runs the layers up to 2 as the cpu does
        np.testing.assert_array_equal(chip[k], cpu[k])
    text = SPEC + "  h4in: {of: net.layer4, kind: input}\n"
    _, art = means(text, "loihi", tmp_path)
    notes = {d.path: d.message for d in art.log.warnings if d.code == "NS440"}
    assert "a probe of net.layer4 reads the weighted sum before its neurons" in notes["layers.net"]  # all on host


@pytest.mark.parametrize("probe, code", [
    ("{of: net.layer6}", "NS203"),                  # the stack has layers 0 to 5
    ("{of: \"net.layer4[16]\"}", "NS203"),          # layer 4 has 16 units
    ("{of: net.layer1, kind: spikes}", "NS209"),    # a pool has no neurons
    ("{of: net.layer2, kind: voltage}", "NS209"),
    ("{of: frame.layer0}", "NS245"),                # not a stack
])
def test_bad_hidden_probes_are_located(tmp_path, probe, code):
    text = SPEC + f"  bad: {probe}\n"
    with pytest.raises(NSpecError) as e:
        nspec.loads(text, path=str(tmp_path / "s.yaml"))
    assert e.value.codes == [code]
    assert e.value.diagnostics[0].loc.line == len(text.splitlines())


def test_a_hidden_layer_is_no_connection_end(tmp_path):
    text = SPEC.replace("probes:", "outputs:\n  y: {dimensions: 16}\nconnections:\n"
                        "  - {from: net.layer4, to: y}\nprobes:")
    with pytest.raises(NSpecError) as e:
        nspec.loads(text, path=str(tmp_path / "s.yaml"))
    assert e.value.codes == ["NS245"]


@pytest.mark.parametrize("target", ["cpu", "loihi"])
def test_a_saved_artifact_reruns_its_hidden_probes_bit_identically(tmp_path, target):
    from nspec.artifact import open_artifact

    art = nspec.compile(nspec.loads(SPEC, path=str(tmp_path / "s.yaml")), target)
    first = art.simulator().run(0.2, {"frame": FRAME})
    art.save(tmp_path / "art")
    again = open_artifact(tmp_path / "art").simulator().run(0.2, {"frame": FRAME})
    assert first["h2"].max() > 0
    for k in first:
        np.testing.assert_array_equal(again[k], first[k])
