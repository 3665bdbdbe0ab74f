"""The report of ``patopt pareto``: the front plot."""

from __future__ import annotations

__all__ = ["plot"]


def plot(front, outset, reference) -> None:
    """pareto.png: the front (blade types against robust AF) beside random mistuning.

    Parameters
    ----------
    front : pandas.DataFrame
        ``blade_types``, ``objective``, ``family``, ``tolerance_range``.
    outset : OutputSet
    reference : ndarray
        The random-mistuning worst AF at each design's tolerance range.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    families = list(dict.fromkeys(front["family"]))
    markers = dict(zip(families, "osD^v<>p"))
    for fam in families:
        f = front[front["family"] == fam]
        ax.scatter(f["blade_types"], f["objective"], marker=markers[fam], s=55, label=fam, zorder=3)
    ax.plot(front["blade_types"], front["objective"], "-", color="0.6", lw=1, zorder=2)
    ax.scatter(
        front["blade_types"],
        reference,
        marker="x",
        color="0.35",
        zorder=3,
        label="random mistuning, same tolerance range (worst disc)",
    )
    for k, r, y in zip(front["blade_types"], reference, front["objective"]):
        ax.plot([k, k], [y, r], ":", color="0.6", lw=0.8)
    for i, (_, row) in enumerate(front.iterrows()):  # labels alternate above and below
        ax.annotate(
            f"{row['family']}, ±{50 * row['tolerance_range']:.1f}%",
            (row["blade_types"], row["objective"]),
            textcoords="offset points",
            xytext=(-20, 8) if i % 2 == 0 else (-20, -14),
            fontsize=7,
        )
    ax.set_xlabel("blade types k")
    ax.set_ylabel("robust AF (objective)")
    ax.set_title("Pareto front: blade types against robust response")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(outset.path("pareto.png"), dpi=120)
    plt.close(fig)
