"""``study.md``: the study table in Markdown (percentages for the % diff columns)."""

from __future__ import annotations


def markdown(table) -> str:
    """The Markdown of ``study.csv``'s table (a pandas DataFrame with a ``pattern`` column)."""
    md = ["| " + " | ".join(table.columns) + " |", "|---" * len(table.columns) + "|"]
    for _, row in table.iterrows():
        cells = [row["pattern"]] + [
            f"{v:.1f}%" if "diff" in c else f"{v:.3f}" for c, v in row.items() if c != "pattern"
        ]
        md.append("| " + " | ".join(cells) + " |")
    return "\n".join(md) + "\n"
