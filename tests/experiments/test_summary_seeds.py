"""Summaries flag confidence intervals from fewer than 5 seeds (NS243) or from one seed (NS244)."""

import json

from nspec.experiments.summary import MIN_SEEDS, render, summarize, to_json


def results(tmp_path, seeds_per_group):
    """A results directory with one group per entry of seeds_per_group (n_neurons = 10, 20, ...)."""
    (tmp_path / "sweep.json").write_text(json.dumps({"name": "few", "params": ["ensembles.a.n_neurons"],
                                                     "metrics": ["rmse"]}))
    lines = ["trial,key,status,target,seed,ensembles.a.n_neurons,rmse,wall_s,nspec_version,spec_sha256,worker,"
             "finished_at,error"]
    trial = 0
    for i, n in enumerate(seeds_per_group):
        for s in range(n):
            lines.append(f"{trial},k{trial},ok,cpu,{s},{10 * (i + 1)},{0.1 + 0.01 * s},1,0,x,w,t,")
            trial += 1
    (tmp_path / "results.csv").write_text("\n".join(lines) + "\n")
    return summarize(tmp_path, plots=False)


def test_two_seeds_warn_with_the_metric_and_the_count(tmp_path):
    s = results(tmp_path, [2, 2])
    few = [w for w in s["warnings"] if w.code in ("NS243", "NS244")]
    assert [w.code for w in few] == ["NS243"]
    assert "'rmse'" in few[0].message and "2 seeds" in few[0].message and "2 of 2" in few[0].message
    assert all(g.stats["rmse"][3] == 2 for g in s["groups"])
    text = render(s)
    assert text.count("]*") == 2 and "NS243" in text
    assert [w["code"] for w in json.loads(to_json(s))["warnings"]] == ["NS243"]


def test_enough_seeds_are_quiet_and_one_seed_is_ns244(tmp_path):
    (tmp_path / "a").mkdir()
    s = results(tmp_path / "a", [MIN_SEEDS, MIN_SEEDS])
    assert not s["warnings"] and "*" not in render(s)
    (tmp_path / "b").mkdir()
    s = results(tmp_path / "b", [MIN_SEEDS, 1, 3])
    few = [w for w in s["warnings"] if w.code in ("NS243", "NS244")]
    assert [w.code for w in few] == ["NS244"] and "1 group(s)" in few[0].message
    assert "1-3 seeds" in few[0].message and "2 of 3" in few[0].message
    assert render(s).count("]*") == 2
