"""docs/nir.md's reader table and the README's list of the tools checked are the rendering of
docs/nir_readers.json, which the cross-check tests write (tests/interchange/readers.py)."""

from __future__ import annotations

import json

from .readers import BEGIN, DOC, END, README, RESULTS, TOOLS, render, sentence, with_block


def test_reader_table_is_generated_from_the_cross_checks():
    data = json.loads(RESULTS.read_text())
    assert DOC.read_text() == with_block(DOC.read_text(), render(data))
    assert README.read_text() == with_block(README.read_text(), sentence(data))
    for text in (DOC.read_text(), README.read_text()):
        assert text.count(BEGIN) == 1 and text.count(END) == 1


def test_every_row_is_a_measurement_within_tolerance():
    """Each row names a tool and direction a test records, and what it holds passed the tests' 5% (the recurrent
    net's spike counts their 7%: tests/interchange/test_snntorch.py)."""
    data = json.loads(RESULTS.read_text())
    assert {k.split("|")[0] for k in data} <= set(TOOLS)
    assert {"snntorch|from|dense", "snntorch|from|conv", "snntorch|from|recurrent", "snntorch|to|dense",
            "snntorch|to|conv", "norse|from|dense", "norse|to|dense"} <= set(data)
    for key, row in data.items():
        tol = {"counts": 0.07} if key == "snntorch|from|recurrent" else {}
        assert all(v is None or 0 <= v < tol.get(name, 0.05) for name, v in row.items()), key


def test_render_is_deterministic():
    data = {"snntorch|to|dense": {"output": 0.0216, "counts": None}, "norse|from|dense": {"output": 4e-6,
                                                                                          "counts": None}}
    assert "| snnTorch 1.0 | nspec → snnTorch 1.0 | dense | 2.2% | not measured |" in render(data)
    assert sentence(data) == ("Checked against Norse 1.1 (its files in), snnTorch 1.0 (reads ours) by running "
                              "both tools on the same nets (docs/nir.md).")
