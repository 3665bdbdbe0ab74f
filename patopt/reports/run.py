"""The report of ``patopt run``: its plots, drawn from the job's results."""

from __future__ import annotations

import numpy as np

__all__ = ["plots"]


def plots(outset, trials, best_d, envelope) -> list:
    """history.png, best_pattern.png and envelope.png of a run (nothing is recomputed).

    Parameters
    ----------
    outset : OutputSet
        Where the files go (``outset.path(name)``).
    trials : pandas.DataFrame
        The finished trials (``trial``, ``value``).
    best_d : ndarray, shape (N,)
        The best pattern's deviations.
    envelope : dict
        :func:`patopt.jobs.run.envelope_data` of the best pattern.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    ax.plot(trials["trial"], trials["value"], ".", alpha=0.6, label="trial")
    ax.plot(trials["trial"], trials["value"].cummin(), "-", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel("objective")
    ax.set_title("Optimisation history")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(outset.path("history.png"), dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6.5, 3.5))
    ax.bar(np.arange(best_d.size), 100 * best_d, color="tab:blue")
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("slot")
    ax.set_ylabel("frequency deviation (%)")
    ax.set_title("Best pattern by slot")
    fig.tight_layout()
    fig.savefig(outset.path("best_pattern.png"), dpi=120)
    plt.close(fig)

    w = envelope["frequency"]
    orders = envelope["orders"]
    eos = list(orders)
    fig, axes = plt.subplots(1, len(eos), figsize=(4.5 * len(eos), 3.5), squeeze=False, sharey=True)
    for k, e in enumerate(eos):
        ax = axes[0, k]
        af = envelope["amplification"][k]
        ax.plot(w, orders[e]["pattern"], label=f"best pattern (AF {af:.3f})")
        ax.plot(w, orders[e]["tuned"], "k--", lw=1, label="tuned")
        ax.set_title(f"{e}EO")
        ax.set_xlabel("frequency")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("max blade amplitude / tuned peak")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(outset.path("envelope.png"), dpi=120)
    plt.close(fig)
    return ["history.png", "best_pattern.png", "envelope.png"]
