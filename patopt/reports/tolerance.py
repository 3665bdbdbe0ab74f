"""``tolerance.png``: the worst case against the tolerance."""

from __future__ import annotations


def plot(path, res, pattern_name):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    if pattern_name is not None:
        t = 100 * res.ranges
        ax.semilogx(t, res.sampled, "o-", ms=3, label="worst of the draws")
        ax.semilogx(t, res.worst, "s-", ms=3, label="searched worst (monotone)")
        ax.axvline(100 * res.tolerance, color="tab:green", ls=":", label="tolerance")
        ax.set_xlabel("tolerance t (%): |delta| <= t")
        ax.set_ylabel("worst AF (max over EOs)")
        ax.set_title(f"{pattern_name}: widest t = {100 * res.tolerance:.3g} %", fontsize=9)
    else:
        ax.semilogx(100 * res.ranges, res.max_af, "o-", ms=3, label="max of the samples")
        q = 100 * (1 - res.allowed)
        ax.semilogx(100 * res.ranges, res.quantile_af, "s-", ms=3, label=f"{q:g} % quantile")
        for lo, hi in res.intervals:
            ax.axvspan(100 * lo, 100 * hi, color="tab:green", alpha=0.15)
        ax.set_xlabel("random mistuning range A (%)")
        ax.set_ylabel("AF (max over EOs)")
        ax.set_title(f"ranges meeting AF {res.target:g} (shaded)", fontsize=9)
    ax.axhline(res.target, color="k", lw=1, ls="--", label="target")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
