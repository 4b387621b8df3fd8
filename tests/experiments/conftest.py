import pytest

SPEC = """\
nspec: 1
name: chan
seed: 0
inputs:
  u: {function: "sin(2 * pi * t)"}
ensembles:
  a: {n_neurons: 30, dimensions: 1}
  c: {n_neurons: 30, dimensions: 2}
connections:
  - {from: u, to: a}
  - {from: u, to: "c[0]"}
probes:
  p: {of: a, synapse: 0.01}
  q: {of: c, synapse: 0.01}
"""

EXPERIMENT = """\
nspec_experiment: 1
name: small
spec: chan.yaml
duration: {duration}
seeds: {seeds}
targets: {targets}
grid:
  ensembles.a.n_neurons: {neurons}
{extra}metrics:
  rmse: {{rmse: p, reference: "sin(2 * pi * t)", filter: [0.005, 0.01], after: 0.05}}
  last: {{final: p}}
  us: {{timing: us_per_step}}
"""


@pytest.fixture
def experiment(tmp_path):
    """Write chan.yaml and an experiment beside it; returns a function of the sweep's shape -> path."""
    (tmp_path / "chan.yaml").write_text(SPEC)

    def write(duration=0.1, seeds="[0, 1]", targets="[cpu]", neurons="[20, 40]", extra="", name="exp.yaml"):
        p = tmp_path / name
        p.write_text(EXPERIMENT.format(duration=duration, seeds=seeds, targets=targets, neurons=neurons, extra=extra))
        return p

    return write


@pytest.fixture(scope="module")
def thread_client():
    """A two-worker in-process cluster: quick to start, enough for the scheduling logic."""
    from dask.distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            yield client
