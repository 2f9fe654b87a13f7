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


def pbt_lineage(rows: list[dict], space, initial: list[dict], best: list[int], path: str,
                title: str = "") -> None:
    """A PBT run at a glance: per searched hyper-parameter, every run's value against the chunk
    (grey; seed 0's population), the best run's schedule along its lineage in black, and under
    them each member's score at every exploit, copied members marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = len(initial)
    seeds = runs // len({row["member"] for row in rows}) if rows else 1
    chunks = sorted({row["chunk"] for row in rows})
    fig, axes = plt.subplots(len(space) + 1, 1, figsize=(8, 2.4 * (len(space) + 1)),
                             sharex=True)
    axes = np.atleast_1d(axes)
    pop = [r for r in range(runs) if r % seeds == 0]  # seed 0's population
    for ax, sp in zip(axes, space):
        for r in pop:
            xs, ys = [0], [initial[r][sp.name]]
            for c in chunks:
                row = next(x for x in rows if x["chunk"] == c and x["run"] == r)
                xs.append(c + 1)
                ys.append(row[sp.name])
            ax.step(xs, ys, where="post", color="0.6", lw=0.8)
        if best:
            segs = _best_schedule(rows, chunks, best[0], initial, sp.name)
            ax.step([x for x, _ in segs], [y for _, y in segs], where="post", color="k", lw=2,
                    label=f"best member (run {best[0]})")
            ax.legend(fontsize=8, loc="best")
        if sp.scale == "log":
            ax.set_yscale("log")
        elif sp.scale == "one_minus_log":
            ax.set_yscale("function", functions=(lambda y: -np.log1p(-np.minimum(y, 1 - 1e-12)),
                                                 lambda u: -np.expm1(-u)))
        ax.set_ylabel(sp.name)
        ax.grid(alpha=0.3)
    ax = axes[-1]
    for r in pop:
        mine = [next(x for x in rows if x["chunk"] == c and x["run"] == r) for c in chunks]
        ax.plot([c + 1 for c in chunks], [x["score"] for x in mine], color="C0", alpha=0.5,
                lw=0.8)
        copied = [x for x in mine if x["parent"] != r]
        ax.scatter([x["chunk"] + 1 for x in copied], [x["score"] for x in copied], color="C3",
                   s=10, zorder=3)
    ax.set_ylabel("score (training return)")
    ax.set_xlabel("chunk (red: the member copied a better one's state after it)")
    ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _best_schedule(rows, chunks, run, initial, name):
    """[(from_chunk, value)] of `name` along run `run`'s lineage."""
    points, r = [], run
    for c in reversed(chunks):
        row = next(x for x in rows if x["chunk"] == c and x["run"] == r)
        points.append((c + 1, row[name]))
        r = row["parent"]
    points.append((0, initial[r][name]))
    points.reverse()
    return points
