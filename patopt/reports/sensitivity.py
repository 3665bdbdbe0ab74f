"""``sensitivity.png``: dAF/d(deviation) per slot, one panel per pattern and engine order."""

from __future__ import annotations

import numpy as np


def plot(path, names, d, grad, eos):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = min(len(names), 6)
    fig, axes = plt.subplots(
        rows, len(eos), figsize=(4.2 * len(eos), 2.6 * rows), squeeze=False, sharex=True
    )
    slots = np.arange(d.shape[1])
    for b in range(rows):
        for k, e in enumerate(eos):
            ax = axes[b, k]
            g = grad[b, :, k]
            ax.bar(slots, g / 100.0, color=np.where(g >= 0, "tab:red", "tab:blue"))
            ax.axhline(0, color="k", lw=0.8)
            ax.set_title(f"{names[b]}, {e}EO", fontsize=9)
            ax.grid(alpha=0.3)
        axes[b, 0].set_ylabel("dAF / d(deviation %)")
    for ax in axes[-1]:
        ax.set_xlabel("slot")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
