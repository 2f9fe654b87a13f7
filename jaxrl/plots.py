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
        seeds = ret.shape[1]
        ax.plot(x, mean, color="C0", label=f"mean of {seeds} seed{'s' * (seeds != 1)}")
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


def sweep_curves(metrics: dict[str, np.ndarray], members: list[dict], seeds_per_member: int,
                 path: str, title: str = "") -> None:
    """One curve (mean over its seeds, min-max band) per sweep member, against env steps."""
    import warnings

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ret, steps = metrics["episode_return"], metrics["env_steps"][:, 0]
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, member in enumerate(members):
        block = ret[:, i * seeds_per_member:(i + 1) * seeds_per_member]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mean, low, high = (np.nanmean(block, 1), np.nanmin(block, 1), np.nanmax(block, 1))
        label = ", ".join(f"{k}={v:g}" for k, v in member.items())
        ax.plot(steps, mean, label=label, color=f"C{i % 10}")
        ax.fill_between(steps, low, high, alpha=0.15, color=f"C{i % 10}")
    ax.set_xlabel("env steps per seed")
    ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))
    ax.set_ylabel("episode return (training)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
