"""Learning-curve plots: mean return over seeds with a min-max band, against env steps and time."""

from __future__ import annotations

import numpy as np


def learning_curve(metrics: dict[str, np.ndarray], path: str, title: str = "") -> None:
    """Write a PNG of episode return vs env steps and vs wall-clock seconds.

    metrics: {column: [chunks, seeds]} as `jaxrl.logging.read_metrics` returns.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ret = metrics["episode_return"]
    steps = metrics["env_steps"][:, 0]
    wall = metrics["wall_time"][:, 0]
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(ret, axis=1)
            low, high = np.nanmin(ret, axis=1), np.nanmax(ret, axis=1)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for ax, x, label in ((axes[0], steps, "env steps per seed"), (axes[1], wall, "wall-clock s")):
        ax.plot(x, mean, color="C0", label=f"mean of {ret.shape[1]} seeds")
        if ret.shape[1] > 1:
            ax.fill_between(x, low, high, color="C0", alpha=0.25, label="min-max over seeds")
        ax.set_xlabel(label)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("episode return (training)")
    axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
