"""Helpers the benchmark scripts share."""

from __future__ import annotations

import json
import os
import sys


def stub_seaborn() -> None:
    """gymnax (0.0.9 and 1.x) imports seaborn, for its Pong's colours, on import; a stand-in
    module spares bringing seaborn and pandas where they are missing. Nothing here renders."""
    import importlib.util
    import types

    if "seaborn" not in sys.modules and importlib.util.find_spec("seaborn") is None:
        sys.modules["seaborn"] = types.ModuleType("seaborn")


def write_json(path: str | None, results: dict) -> None:
    """Write `results` to `path` (if given) atomically: a killed run leaves no half-written file."""
    if not path:
        return
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(results, f, indent=2)
    os.replace(tmp, path)


def plot_throughput(rows: list[dict], path: str | None, title: str) -> None:
    """Steps/s against batch size, one colour per env: ours solid, gymnax dashed, gymnasium's
    single CPU env dotted; log-log. Written atomically as a PNG."""
    if not path or not rows:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    for i, env_id in enumerate(dict.fromkeys(r["env"] for r in rows)):
        mine = [r for r in rows if r["env"] == env_id]
        n = [r["num_envs"] for r in mine]
        colour = f"C{i}"
        ax.plot(n, [r["ours"]["steps_per_s"] for r in mine], "-o", color=colour, ms=3,
                label=f"{env_id} ours")
        peer = [(r["num_envs"], r["gymnax"]["steps_per_s"]) for r in mine if r.get("gymnax")]
        if peer:
            ax.plot(*zip(*peer), "--", color=colour, label=f"{env_id} gymnax")
        gym1 = mine[0].get("gymnasium_single")
        if gym1:
            ax.axhline(gym1["steps_per_s"], color=colour, ls=":", lw=1)
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("parallel envs")
    ax.set_ylabel("env steps / s")
    ax.set_title(title + "  (dotted: gymnasium, one CPU env)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)
