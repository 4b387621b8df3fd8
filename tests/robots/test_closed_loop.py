"""The founding paper's rover, closed loop with MuJoCo, in the default run: shortened runs of
the 60 s headline (specs/rover/README.md) that must reach a stated number of targets.

At seed 0 the first targets are reached at about 2.4 s, 4.6 s and 7.0 s on every target
(measured with the turning_circle law and 50 Hz cameras, results/rover_seeds_*: rover_nef
cpu 2.38/4.56/7.02 s, loihi 2.37/4.53/6.97 s; rover_full loihi 2.50/4.60/7.13 s; with the
paper's law rover_full cpu took 2.41/4.69/7.01 s), so a 5 s run of rover_nef must reach 2
and a 3 s run of rover_full (its spiking vision stack costs ~3 ms a step on cpu) must reach 1. The 60 s counts are
produced by bench/reproduce.py; the 10 s rover_nef run is the slow test in test_robots.py.
"""

import pytest

mujoco = pytest.importorskip("mujoco")

import nspec  # noqa: E402
from nspec.robots import loop  # noqa: E402

from .test_robots import ROVER  # noqa: E402

pytestmark = pytest.mark.mujoco

CASES = [  # spec, target, seconds simulated, targets it must reach
    ("rover_nef", "cpu", 5.0, 2),
    ("rover_nef", "loihi", 5.0, 2),
    ("rover_full", "cpu", 3.0, 1),
    ("rover_full", "loihi", 3.0, 1),
]


@pytest.mark.parametrize("spec,target,seconds,targets", CASES, ids=[f"{s}-{t}" for s, t, *_ in CASES])
def test_rover_reaches_targets(spec, target, seconds, targets):
    art = nspec.compile(ROVER / f"{spec}.yaml", target)
    s = loop.setup(art.robot.robot, art.robot.mjcf_path, art.graph.dt, seed=0)
    metrics = loop.run(s, art.simulator(), seconds).metrics
    assert metrics["targets_reached"] >= targets, metrics["reach_times"]
    assert metrics["reach_times"][0] < 2.6  # the first target, at about 2.4-2.5 s on every target
