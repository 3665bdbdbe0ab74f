"""The build sheet: ``sequence.md``, ``sequence.png`` and the lines ``patopt sequence`` prints."""

from __future__ import annotations

import numpy as np


def build_sheet(data) -> list:
    n = len(data["order"])
    return [
        (j, s, d, w, 360.0 * j / n)
        for j, (s, d, w) in enumerate(
            zip(data["order"], data["deviations"], data["moment_weights"])
        )
    ]


def _fig_line(name, f, unit):
    if f is None:
        return f"| {name} | - | - | - |"
    nom = ", ".join(f"{e}EO {v:.3f}" for e, v in f["nominal_amplification"].items())
    return f"| {name} | {f['objective']:.4f} | {nom} | {f['unbalance']:.4g} |"


def _label(data) -> list:
    """The warning lines when balance-only is recommended instead of the searched order."""
    v = data.get("validation") or {}
    if data.get("recommended") != "balance_only" and v.get("better_than_balance_only", True):
        return []
    return [f"> **{v.get('label', 'not better than balance-only')}**", ""]


def _method_line(data) -> str:
    ex = data.get("exact") or {}
    if data.get("optimal"):
        return (
            f"- **proven optimal**: every one of the {ex.get('n_feasible')} distinct orders "
            f"within the limit was evaluated (best {ex.get('best', 0):.4f}, worst "
            f"{ex.get('worst', 0):.4f})"
        )
    if ex:
        feas = ex.get("n_feasible")
        return (
            f"- search result (not proven optimal; no bound on the gap): {ex.get('n_distinct')} "
            f"distinct orders{'' if feas is None else f', {feas} within the limit'}; "
            f"{ex.get('reason')}"
        )
    return ""


def validation_lines(data) -> list:
    """The out-of-sample section: fresh draws the search never saw."""
    v = data.get("validation")
    if not v:
        return []

    def fig(name, f):
        if not f:
            return f"| {name} | - | - |"
        lo, hi = f["ci95"]
        return f"| {name} | {f['mean']:.4f} | {lo:.4f} to {hi:.4f} |"

    pb, pr = v["p_beats_balance_only"], v.get("p_beats_random_median")
    lines = [
        "",
        "## Out of sample",
        "",
        f"{v['n_sets']} fresh sets of {v['n_draws']} draws of the measurement error "
        f"(frequency uncertainty +-{100 * v['frequency_uncertainty']:g} %), never seen by the "
        f"search; {v['n_random']} of the random balanced orders.",
        "",
        "| order | objective on fresh draws (mean) | 95 % interval |",
        "|---|---:|---|",
        fig("recommended (searched)" if data.get("searched") else "recommended", v["recommended"]),
        fig((v.get("comparators") or {}).get("balance_only", "balance only"), v["balance_only"]),
        fig(
            "median of the other options" if v.get("comparators") else "random median",
            v.get("random_median"),
        ),
        "",
        f"- the searched order responds less than balance-only on "
        f"{100 * pb['p']:.0f} % of the possible true discs (95 % interval "
        f"{100 * pb['ci95'][0]:.0f} to {100 * pb['ci95'][1]:.0f} %)"
        + (
            ""
            if not pr
            else f", and less than the median random balanced order on {100 * pr['p']:.0f} %"
        ),
    ]
    if v.get("percentile"):
        ins = (data.get("baselines") or {}).get("random", {}).get("percentile", float("nan"))
        lines.append(
            f"- its percentile among the random balanced orders on fresh draws: "
            f"{v['percentile']['mean']:.1f} (in sample: {ins:.1f})"
        )
    g = v["gain_vs_balance_only"]
    lines.append(
        f"- expected gain over balance-only: {100 * g['mean']:.1f} % of the objective "
        f"(95 % interval {100 * g['ci95'][0]:.1f} to {100 * g['ci95'][1]:.1f} %)"
    )
    return lines


def why_lines(data) -> list:
    """The "why this order" section in plain words."""
    w = data.get("why")
    if not w:
        return []
    lines = ["", "## Why this order", ""]
    v = data.get("validation")
    if v:
        g, pb = v["gain_vs_balance_only"], v["p_beats_balance_only"]
        lines.append(
            f"- Expected gain over balancing alone: {100 * g['mean']:.1f} % lower objective "
            f"on fresh draws (95 % interval {100 * g['ci95'][0]:.1f} to "
            f"{100 * g['ci95'][1]:.1f} %); on {100 * pb['p']:.0f} % of the possible true "
            "discs the searched order responds less than the balance-only one."
        )
    top = ", ".join(
        f"slot {t['slot']} ({t['serial']}: {t['sensitivity']:+.3g} per unit deviation)"
        for t in w["top_slots"]
    )
    lines.append(f"- The blades that matter most (objective sensitivity): {top}.")
    near = w.get("nearest_pattern")
    if near:
        lines.append(
            f"- The arranged deviations resemble the {near['name']} pattern most "
            f"(correlation {near['correlation']:+.2f}); a sanity check against the "
            "intentional-mistuning patterns."
        )
    return lines


def markdown(data) -> str:
    """The Markdown build sheet."""
    unit = data["moment_weight_unit"]
    lim = data["balance_limit"]
    lines = [
        "# Blade-assembly build sheet",
        "",
        *_label(data),
        f"- blades: `{data.get('blades')}`; config: `{data.get('config')}`",
        f"- objective: {data['objective_name']} (max over EOs "
        f"{', '.join(str(e) for e in data['engine_orders'])})",
        f"- balance limit: {'none' if lim is None else f'{lim:g} {unit}'}; residual unbalance "
        f"{data['unbalance']:.4g} {unit} at {data['unbalance_angle_deg']:.1f} deg",
        f"- symmetries exploited: {', '.join(data['symmetries']) or 'none'}; "
        f"{data['evaluations']} distinct orders evaluated; seed {data['seed']}, "
        f"effort {data['effort']:g}" + ("" if data["complete"] else "; **search interrupted**"),
        _method_line(data),
        "",
        "| slot | angle (deg) | serial | deviation (%) | moment weight (" + unit + ") |",
        "|---:|---:|---|---:|---:|",
    ]
    for j, s, d, w, a in build_sheet(data):
        lines.append(f"| {j} | {a:.1f} | {s} | {100 * d:+.3f} | {w:.1f} |")
    lines += [
        "",
        "## Figures",
        "",
        f"| order | objective | nominal AF | unbalance ({unit}) |",
        "|---|---:|---|---:|",
        _fig_line("recommended", data, unit),
    ]
    b = data.get("baselines") or {}
    for name in ("as_listed", "balance_only"):
        if b.get(name):
            lines.append(_fig_line(name.replace("_", " "), b[name], unit))
    if data.get("searched"):
        lines.append(_fig_line("searched (not recommended)", data["searched"], unit))
    if data.get("worst"):
        lines.append(_fig_line("worst (balanced)", data["worst"], unit))
    r = b.get("random") or {}
    if r.get("n"):
        lines += [
            "",
            f"Random baseline: {r['n']} random orders, each repaired to the balance limit by "
            "greedy swaps (random orders almost never meet a tight limit): objective 5/50/95 % "
            f"= {r['p5']:.4f} / {r['p50']:.4f} / {r['p95']:.4f}; the recommendation is at the "
            f"{r['percentile']:.1f}th percentile (the share of random balanced orders below it).",
        ]
    lines += validation_lines(data)
    lines += why_lines(data)
    if data.get("replace"):
        lines += ["", "## Replacement options", ""]
        lines += [
            "| option | moves | objective | unbalance | description |",
            "|---|---:|---:|---:|---|",
        ]
        for i, o in enumerate(data["replace"]["options"]):
            lines.append(
                f"| {i} | {o['moved']} | {o['objective']:.4f} | {o['unbalance']:.4g} | "
                f"{o['description']} |"
            )
    return "\n".join(lines) + "\n"


def plot(path, data) -> None:
    """Polar plot: deviation per slot; the unbalance vectors and the limit circle."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(data["order"])
    theta = 2 * np.pi * np.arange(n) / n
    dev = 100 * np.array(data["deviations"])
    fig = plt.figure(figsize=(11, 5.2))
    ax = fig.add_subplot(1, 2, 1, projection="polar")
    r0 = max(float(np.abs(dev).max()), 1e-3) * 1.5
    colors = np.where(dev >= 0, "tab:red", "tab:blue")
    ax.bar(theta, dev, width=2 * np.pi / n * 0.8, bottom=r0, color=colors, alpha=0.8)
    ax.plot(np.linspace(0, 2 * np.pi, 200), np.full(200, r0), "k-", lw=0.6)
    if n <= 60:
        for t, s in zip(theta, data["order"]):
            ax.text(t, r0 + np.abs(dev).max() * 1.15, s, fontsize=5, ha="center", va="center")
    ax.set_yticklabels([])
    ax.set_title("deviation per slot (%; red above, blue below nominal)", fontsize=9)
    ax2 = fig.add_subplot(1, 2, 2, projection="polar")
    unit = data["moment_weight_unit"]
    vecs = [("recommended", data["unbalance"], data["unbalance_angle_deg"], "tab:green")]
    rmax = data["unbalance"]
    lim = data["balance_limit"]
    if lim is not None:
        ax2.plot(np.linspace(0, 2 * np.pi, 200), np.full(200, lim), "r--", lw=1, label="limit")
        rmax = max(rmax, lim)
    for name, mag, ang, c in vecs:
        ax2.annotate(
            "",
            xy=(np.deg2rad(ang), mag),
            xytext=(0, 0),
            arrowprops=dict(arrowstyle="->", color=c, lw=2),
        )
        ax2.plot([], [], color=c, label=f"{name} |U| = {mag:.3g} {unit}")
    ax2.set_rlim(0, rmax * 1.15 if rmax > 0 else 1)
    ax2.legend(loc="lower left", fontsize=7, bbox_to_anchor=(-0.1, -0.15))
    ax2.set_title(f"residual unbalance ({unit})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def summary_lines(data) -> list:
    """What ``patopt sequence`` prints."""
    unit = data["moment_weight_unit"]
    lines = []
    if data.get("replace"):
        opts = data["replace"]["options"]
        rep = data["replace"]
        lines.append(
            f"assembled disc: objective {rep['current']['objective']:.4f}, "
            f"|U| {rep['current']['unbalance']:.4g} {unit}"
        )
        if rep["recommended"] is not None:
            o = opts[rep["recommended"]]
            lines.append(
                f"recommended ({rep['rule']}): {o['description']}: objective "
                f"{o['objective']:.4f}, |U| {o['unbalance']:.4g} {unit}"
            )
        for i, o in enumerate(opts[:5]):
            lines.append(
                f"option {i}: {o['description']}: objective {o['objective']:.4f}, "
                f"|U| {o['unbalance']:.4g} {unit}"
            )
        return lines
    b = data["baselines"]
    lim = data["balance_limit"]
    lines.append(
        f"recommended order (slot 0 first): {' '.join(data['order'])}"
        + ("" if data["complete"] else "  [interrupted: best so far]")
    )
    lines.append(
        f"objective {data['objective']:.4f}, nominal AF "
        + ", ".join(f"{e}EO {v:.3f}" for e, v in data["nominal_amplification"].items())
        + f", |U| {data['unbalance']:.4g} {unit}"
        + ("" if lim is None else f" (limit {lim:g})")
    )
    lines.append(
        f"as listed {b['as_listed']['objective']:.4f} (|U| {b['as_listed']['unbalance']:.4g}), "
        f"balance only {b['balance_only']['objective']:.4f} "
        f"(|U| {b['balance_only']['unbalance']:.4g})"
    )
    r = b["random"]
    if r.get("n"):
        lines.append(
            f"random balanced orders (n = {r['n']}, repaired to the limit): 5/50/95 % "
            f"{r['p5']:.4f} / {r['p50']:.4f} / {r['p95']:.4f}; recommendation at percentile "
            f"{r['percentile']:.1f}"
        )
    if data.get("worst"):
        lines.append(f"worst balanced order: objective {data['worst']['objective']:.4f}")
    if data.get("optimal"):
        lines.append(f"proven optimal: all {data['exact']['n_feasible']} distinct orders evaluated")
    v = data.get("validation")
    if v:
        pb = v["p_beats_balance_only"]
        lines.append(
            f"out of sample ({v['n_sets']} x {v['n_draws']} fresh draws): recommended "
            f"{v['recommended']['mean']:.4f}, balance only {v['balance_only']['mean']:.4f}; "
            f"P(beats balance only) = {100 * pb['p']:.0f} % "
            f"[{100 * pb['ci95'][0]:.0f}, {100 * pb['ci95'][1]:.0f}]"
        )
        if v.get("label"):
            lines.append(f"NOTE: {v['label']}")
    return lines
