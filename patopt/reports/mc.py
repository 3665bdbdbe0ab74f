"""The report of ``patopt mc``: its plots, drawn from the Monte-Carlo result."""

from __future__ import annotations

import numpy as np

__all__ = ["plots"]


def plots(result, best_fits, outset) -> list[str]:
    """af_vs_range.png, histograms_max.png and cdf_max.png from a Monte-Carlo result.

    Parameters
    ----------
    result : patopt.stats.MonteCarloResult
    best_fits : dict
        (range index, EO index, "max") -> the best fitted distribution.
    outset : OutputSet
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    eos = result.engine_orders
    r_pct = 100 * result.ranges
    fig, axes = plt.subplots(1, len(eos), figsize=(4.5 * len(eos), 3.8), squeeze=False, sharey=True)
    for k, e in enumerate(eos):
        ax = axes[0, k]
        ax.plot(r_pct, result.disc_max[:, k].max(axis=1), "o-", label="max")
        ax.plot(r_pct, result.disc_mean[:, k].mean(axis=1), "s-", label="mean")
        ax.plot(r_pct, result.disc_min[:, k].min(axis=1), "^-", label="min")
        ax.fill_between(
            r_pct,
            np.quantile(result.disc_max[:, k], 0.05, axis=1),
            np.quantile(result.disc_max[:, k], 0.95, axis=1),
            alpha=0.2,
            label="per-disc max, 5-95 %",
        )
        ax.set_xscale("log")
        ax.set_xlabel("tolerance range ± (%)")
        ax.set_title(f"{e}EO")
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].set_ylabel("amplification factor")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"Random mistuning, {result.blade_af.shape[2]} discs per range")
    fig.tight_layout()
    fig.savefig(outset.path("af_vs_range.png"), dpi=120)
    plt.close(fig)
    written.append("af_vs_range.png")

    picks = sorted({0, int(np.argmax(result.disc_max[:, 0].max(axis=1))), len(result.ranges) - 1})
    for kind in ("hist", "cdf"):
        fig, axes = plt.subplots(
            len(eos), len(picks), figsize=(4 * len(picks), 3 * len(eos)), squeeze=False
        )
        for k, e in enumerate(eos):
            for j, i in enumerate(picks):
                ax = axes[k, j]
                x = np.sort(result.disc_max[i, k])
                fit = best_fits.get((i, k, "max"))
                grid = np.linspace(x.min(), x.max(), 200)
                if kind == "hist":
                    ax.hist(x, bins="sturges", density=True, alpha=0.5, label="per-disc max")
                    if fit is not None:
                        ax.plot(grid, fit.distribution.pdf(grid), label=f"{fit.name} (best)")
                else:
                    ax.step(x, np.arange(1, x.size + 1) / x.size, where="post", label="empirical")
                    if fit is not None:
                        ax.plot(grid, fit.distribution.cdf(grid), label=f"{fit.name} (best)")
                ax.set_title(f"{e}EO, ±{100 * result.ranges[i]:g}%", fontsize=9)
                ax.set_xlabel("max AF of a disc")
                ax.legend(fontsize=7)
        fig.tight_layout()
        name = "histograms_max.png" if kind == "hist" else "cdf_max.png"
        fig.savefig(outset.path(name), dpi=110)
        plt.close(fig)
        written.append(name)
    return written
