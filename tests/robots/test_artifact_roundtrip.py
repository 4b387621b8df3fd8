"""Robot specs through an artifact: compile, save, open, run; the reopened run equals the in-memory run bit for bit.

Closed loops of 30 ms (the rovers, nspec.robots.loop) and one 30 ms reach (the arm, nspec.robots.arm's
reach_loop): every probe the same, and on loihi the chip's event counts and cost estimate (what
``nspec run`` writes to cost.json) too. rover_full on loihi has its vision net on the chip (conv1 a
shared-weight convolution table: the tables that once failed to reopen, NS302), and once more with its
first 1x1 convolution on the chip as well (the pixels as on/off spikes).
"""

import json
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import nspec  # noqa: E402
from nspec.cli import main  # noqa: E402
from nspec.robots import arm, loop  # noqa: E402
from nspec.targets.loihi import chip as chips  # noqa: E402

pytestmark = pytest.mark.mujoco
ROOT = Path(__file__).resolve().parents[2]
SECONDS = 0.03
TARGETS = ("cpu", "torch", "loihi")


def _target(target: str) -> str:
    if target == "torch":
        pytest.importorskip("torch")
    return target


def rover_run(art) -> tuple[dict, dict | None]:
    s = loop.setup(art.robot.robot, art.robot.mjcf_path, art.graph.dt, seed=0)
    sim = art.simulator()
    res = loop.run(s, sim, SECONDS)
    return {**{k: np.asarray(v) for k, v in res.data.items()}, **{f"metric:{k}": v for k, v in res.metrics.items()
                                                                   if not isinstance(v, (list, dict))}}, \
        (sim.cost() if hasattr(sim, "cost") else None)


def arm_run(art, ls) -> tuple[dict, dict | None]:
    s = arm.setup_from_spec(ls, {"reaches": 1, "reach_time": SECONDS, "move_time": SECONDS})
    sim = art.simulator()
    res = arm.reach_loop(s, sim, timings=False)
    data = {k: np.asarray(v) for k, v in sim.data.items()}
    return {**data, **{f"metric:{k}": np.asarray(v) for k, v in res.items()}}, \
        (sim.cost() if hasattr(sim, "cost") else None)


def same(a: dict, b: dict) -> None:
    """Every probe and metric equal, bit for bit (wall-clock times aside)."""
    assert a.keys() == b.keys() and len(a) > 1
    for k in a:
        if k in ("metric:wall_s", "metric:realtime_factor") or k.endswith("_us"):
            continue
        assert np.array_equal(np.asarray(a[k]), np.asarray(b[k])), k


def roundtrip(tmp_path: Path, spec: str, target: str, run, options=None):
    ls = nspec.load(ROOT / spec)
    art = nspec.compile(ls, _target(target), options=options)
    art.save(tmp_path / "art")
    back = nspec.open(tmp_path / "art")
    first, cost = run(art) if run is rover_run else run(art, ls)
    again, cost_back = run(back) if run is rover_run else run(back, ls)
    same(first, again)
    assert json.dumps(cost, sort_keys=True) == json.dumps(cost_back, sort_keys=True)
    assert (cost is not None) == (target == "loihi")
    return art


def _slow_but(keep: str):
    return [pytest.param(t, marks=pytest.mark.slow) if t != keep else t for t in TARGETS]


@pytest.mark.parametrize("target", _slow_but("loihi"))  # cpu, torch: 10-16 s each on the shared 2 cores
def test_rover_nef_reopens_and_reruns_bit_for_bit(tmp_path, target):
    roundtrip(tmp_path, "specs/rover/rover_nef.yaml", target, rover_run)


@pytest.mark.parametrize("target", TARGETS)
def test_the_arm_reopens_and_reruns_bit_for_bit(tmp_path, target):
    roundtrip(tmp_path, "specs/arm/arm_adaptive.yaml", target, arm_run)


@pytest.mark.parametrize("target", _slow_but("loihi"))
def test_rover_full_reopens_and_reruns_bit_for_bit(tmp_path, target):
    art = roundtrip(tmp_path, "specs/rover/rover_full.yaml", target, rover_run)
    if target == "loihi":  # the vision net on the chip, conv1 as a shared-weight convolution table
        chip = chips.get(art.graph)
        assert any(isinstance(t, chips.ConvSynapseTable) for t in chip.synapses)
        assert "vision:layer3:neuron" in chip.partition.layers


@pytest.mark.slow
def test_rover_full_with_its_first_convolution_on_the_chip_reopens_and_reruns_bit_for_bit(tmp_path):
    art = roundtrip(tmp_path, "specs/rover/rover_full.yaml", "loihi", rover_run, options={"on_host": ()})
    assert "vision:layer0:neuron" in chips.get(art.graph).partition.layers


def test_rover_full_compile_then_run_from_the_cli(tmp_path):
    """`nspec compile specs/rover/rover_full.yaml --target loihi -o D && nspec run D` (NS302 before)."""
    d = tmp_path / "D"
    assert main(["compile", str(ROOT / "specs/rover/rover_full.yaml"), "--target", "loihi", "-o", str(d)]) == 0
    assert main(["run", str(d), "--duration", str(SECONDS), "-o", str(tmp_path / "out"), "--no-plots",
                 "--quiet"]) == 0
    cost = json.loads((tmp_path / "out" / "cost.json").read_text())
    assert cost and (tmp_path / "out" / "metrics.json").is_file()
