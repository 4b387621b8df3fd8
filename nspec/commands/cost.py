"""cost.json and its figure in a run folder (a loihi run), and printing them again (``nspec report``)."""

from __future__ import annotations

import json


def write_cost(sim, out, fmt: str | None, plots: bool) -> list:
    """When the simulator counts chip events (the loihi emulator): cost.json (and cost.FMT, energy per core)
    into the run folder ``out``; prints the estimate. Returns the paths written."""
    if not hasattr(sim, "cost"):
        return []
    from ..targets.loihi import energy

    cost = sim.cost()
    written = [out.write("cost.json", energy.dumps(cost) + "\n")]
    if plots:
        from ..plots import save

        fig = energy.figure(cost)
        written.append(out.write(f"cost.{fmt or 'png'}", lambda f: save(fig, f, fmt or "png")))
    print(energy.text(cost), end="")
    return written


def cost_report(text: str) -> tuple[str | None, str]:
    """(a run folder's cost.json as the report prints it, "") or (None, why it is not one nspec wrote): the file
    is untrusted, so every value the text prints is checked first (energy.check)."""
    from ..targets.loihi import energy

    try:
        cost = json.loads(text)
    except (ValueError, RecursionError):  # not JSON, or nested past the parser's depth
        return None, "it is not JSON"
    why = energy.check(cost)
    return (None, why) if why else (energy.text(cost), "")
