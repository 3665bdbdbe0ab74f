"""The build sheet: ``sequence.csv``, ``sequence.md``, ``sequence.png`` and the lines
``patopt sequence`` prints.

One slot convention everywhere (:data:`SLOT_CONVENTION`): slots are numbered 1..N, slot 1
at the reference mark at the top (12 o'clock), counted clockwise viewed from the front
of the engine (looking aft); a slot's angle and the unbalance angle are in degrees
clockwise from slot 1.
"""

from __future__ import annotations

import csv
import io
import math

import numpy as np

__all__ = [
    "SLOT_CONVENTION",
    "CONVENTION_TEXT",
    "build_sheet",
    "slots",
    "csv_text",
    "label_text",
    "spreadsheet_cell",
    "md_cell",
    "markdown",
    "gain_words",
    "validation_lines",
    "why_lines",
    "plot",
    "summary_lines",
]

#: How slots are numbered in every file (``sequence.json`` ``slot_convention``).
SLOT_CONVENTION = {
    "first": 1,
    "reference": "slot 1 at the reference mark, at the top (12 o'clock)",
    "direction": "clockwise from front",
}

#: The convention in one line (sequence.csv's first line, sequence.md).
CONVENTION_TEXT = (
    "slots 1..N: slot 1 at the reference mark at the top (12 o'clock); counted clockwise "
    "viewed from the front of the engine (looking aft); angles in degrees clockwise from slot 1"
)


def build_sheet(data) -> list:
    """The build sheet rows ``(slot, serial, deviation, moment_weight, angle_deg)``;
    ``slot`` from 1, ``angle_deg`` clockwise from slot 1 (viewed from the front)."""
    n = len(data["order"])
    return [
        (j + 1, s, d, w, 360.0 * j / n)
        for j, (s, d, w) in enumerate(
            zip(data["order"], data["deviations"], data["moment_weights"])
        )
    ]


def slots(data) -> list:
    """``sequence.json`` ``slots``: one dict per slot, ``slot`` from 1 (see
    :data:`SLOT_CONVENTION`), ``serial``, ``angle_deg``, ``deviation`` (fraction) and
    ``moment_weight`` (the config's unit)."""
    return [
        {"slot": j, "serial": s, "angle_deg": a, "deviation": d, "moment_weight": w}
        for j, s, d, w, a in build_sheet(data)
    ]


def _is_number(text: str) -> bool:
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False


def spreadsheet_cell(value) -> str:
    """A CSV cell a spreadsheet shows as text, never runs: a text cell starting with
    ``= + - @``, a tab or a carriage return gets a leading ``'``; numbers (``-0.5``)
    stay numbers."""
    text = value if isinstance(value, str) else format(value, ".8g")
    if text and text[0] in "=+-@\t\r" and not _is_number(text):
        return "'" + text
    return text


def csv_text(data) -> str:
    """``sequence.csv``: a first line stating the slot convention (and, when balance-only
    is recommended, the 80 % rule's label: :func:`label_text`), then
    ``slot, serial, deviation, moment_weight, angle_deg`` through the ``csv`` module
    (quoted where needed; formula-like cells neutralised by :func:`spreadsheet_cell`)."""
    buf = io.StringIO()
    note = label_text(data)
    buf.write(f"# {CONVENTION_TEXT}" + (f"; NOTE: {note}" if note else "") + "\n")
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["slot", "serial", "deviation", "moment_weight", "angle_deg"])
    for j, s, d, w, a in build_sheet(data):
        writer.writerow(
            [str(j), spreadsheet_cell(s), spreadsheet_cell(d), spreadsheet_cell(w), f"{a:.6g}"]
        )
    return buf.getvalue()


def md_cell(value) -> str:
    """Text safe in a Markdown table cell: ``\\``, ``|`` and backticks escaped, ``<``
    as ``&lt;``, line breaks as spaces."""
    text = str(value)
    text = text.replace("\\", "\\\\").replace("|", "\\|").replace("`", "\\`")
    text = text.replace("<", "&lt;")
    return " ".join(text.splitlines())


def _fig_line(name, f, unit):
    if f is None:
        return f"| {name} | - | - | - |"
    nom = ", ".join(f"{e}EO {v:.3f}" for e, v in f["nominal_amplification"].items())
    return f"| {name} | {f['objective']:.4f} | {nom} | {f['unbalance']:.4g} |"


def label_text(data) -> str | None:
    """The 80 % rule's label (``validation.label``) when balance-only is recommended
    instead of the searched order, else None: the same words in every output."""
    v = data.get("validation") or {}
    if data.get("recommended") != "balance_only" and v.get("better_than_balance_only", True):
        return None
    return v.get("label", "not better than balance-only: balance-only is recommended")


def _label(data) -> list:
    """The warning lines when balance-only is recommended instead of the searched order."""
    note = label_text(data)
    return [] if note is None else [f"> **{md_cell(note)}**", ""]


def _method_line(data) -> str:
    ex = data.get("exact") or {}
    if data.get("optimal") and ex.get("method") == "pruned enumeration":
        return (
            f"- **proven optimal**: every one of the {ex.get('n_feasible')} distinct orders "
            f"within the limit was bounded, and the {ex.get('n_evaluated')} whose bound could "
            f"beat the best were evaluated (best {ex.get('best', 0):.4f}; the worst not "
            "proven)"
        )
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
            else f", and less than the median random balanced order on {100 * pr['p']:.0f} % "
            f"(95 % interval {100 * pr['ci95'][0]:.0f} to {100 * pr['ci95'][1]:.0f} %)"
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


def gain_words(v) -> str:
    """The expected gain over balance-only and its uncertainty in plain words."""
    g, pb = v["gain_vs_balance_only"], v["p_beats_balance_only"]
    lo, hi = 100 * g["ci95"][0], 100 * g["ci95"][1]
    size = (
        f"{100 * g['mean']:.1f} % lower objective than balancing alone"
        if g["mean"] >= 0
        else f"{-100 * g['mean']:.1f} % higher (worse) objective than balancing alone"
    )
    return (
        f"Expected gain over balancing alone: the searched order has a {size} on fresh "
        f"draws (95 % interval of the gain {lo:.1f} to {hi:.1f} %); on {100 * pb['p']:.0f} % "
        "of the possible true discs it responds less than the balance-only order "
        f"({'enough' if v.get('better_than_balance_only') else 'not enough'}: the rule "
        f"asks for {100 * v.get('threshold', 0.8):.0f} %)."
    )


def why_lines(data) -> list:
    """The "why this order" section in plain words."""
    w = data.get("why")
    if not w:
        return []
    lines = ["", "## Why this order", ""]
    v = data.get("validation")
    if v:
        lines.append(f"- {gain_words(v)}")
    top = ", ".join(
        f"slot {t['slot']} ({md_cell(t['serial'])}: {t['sensitivity']:+.3g} per unit deviation)"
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
        f"- blades: {md_cell(data.get('blades'))}; config: {md_cell(data.get('config'))}",
        f"- objective: {data['objective_name']} (max over EOs "
        f"{', '.join(str(e) for e in data['engine_orders'])})",
        f"- balance limit: {'none' if lim is None else f'{lim:g} {unit}'}; residual unbalance "
        f"{data['unbalance']:.4g} {unit} at {data['unbalance_angle_deg']:.1f} deg (clockwise "
        "from slot 1, viewed from the front)",
        f"- symmetries exploited: {', '.join(data['symmetries']) or 'none'}; "
        f"{data['evaluations']} distinct orders evaluated; seed {data['seed']}, "
        f"effort {data['effort']:g}" + ("" if data["complete"] else "; **search interrupted**"),
        _method_line(data),
        "",
        f"Slots: {CONVENTION_TEXT}.",
        "",
        "| slot | angle (deg) | serial | deviation (%) | moment weight (" + md_cell(unit) + ") |",
        "|---:|---:|---|---:|---:|",
    ]
    for j, s, d, w, a in build_sheet(data):
        lines.append(f"| {j} | {a:.1f} | {md_cell(s)} | {100 * d:+.3f} | {w:.1f} |")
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
            f"= {r['p5']:.4f} / {r['p50']:.4f} / {r['p95']:.4f}; the "
            f"{'searched order (not recommended)' if data.get('searched') else 'recommendation'}"
            f" is at the {r['percentile']:.1f}th percentile (the share of random balanced "
            "orders below it).",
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
                f"{md_cell(o['description'])} |"
            )
    return "\n".join(lines) + "\n"


def _orient(ax) -> None:
    """Slot 1 at the top, slots clockwise (the disc viewed from the front)."""
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)


def plot(path, data) -> None:
    """Polar plots drawn in the slot convention (:data:`SLOT_CONVENTION`): slot 1 at the
    top, slots clockwise as viewed from the front; left, the deviation per slot with the
    slot number and serial at each slot; right, the residual unbalance vector (magnitude
    in the moment-weight unit, angle in degrees clockwise from slot 1) and the limit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(data["order"])
    theta = 2 * np.pi * np.arange(n) / n
    dev = 100 * np.array(data["deviations"])
    size = 8 if n <= 30 else 6 if n <= 60 else 4
    longest = max(len(f"{n}: {s}") for s in data["order"])
    room = longest * size * 0.62 / 72 + 0.4  # inches of label outside the rim
    disc = 5.5  # the disc's diameter, inches
    left_w = disc + 2 * room
    width, height = left_w + 7.0, max(disc + 2 * room + 1.2, 7.5)
    fig = plt.figure(figsize=(width, height))
    ax = fig.add_axes(
        [room / width, (room + 0.2) / height, disc / width, disc / height], projection="polar"
    )
    _orient(ax)
    span = max(float(np.abs(dev).max()), 1e-3)
    r0 = span * 1.5
    colors = np.where(dev >= 0, "tab:red", "tab:blue")
    ax.bar(theta, dev, width=2 * np.pi / n * 0.8, bottom=r0, color=colors, alpha=0.8)
    ax.plot(np.linspace(0, 2 * np.pi, 200), np.full(200, r0), "k-", lw=0.6)
    for k, (t, s) in enumerate(zip(theta, data["order"])):
        deg = float(np.rad2deg(t))
        right = deg < 180  # text runs outwards from the rim, upright on both halves
        ax.text(
            t, r0 + span * 1.08, f"{k + 1}: {s}", fontsize=size,
            ha="left" if right else "right", va="center",
            rotation=(90 - deg) if right else (270 - deg), rotation_mode="anchor",
            clip_on=False,
        )  # fmt: skip
    ax.set_rlim(0, r0 + span * 1.05)
    ax.set_xticks([])
    ax.set_yticklabels([])
    ax.set_title(
        "deviation per slot (%; red above, blue below nominal), slot number: serial\n"
        "slot 1 at the reference mark at the top; clockwise viewed from the front (looking aft)",
        fontsize=9,
        pad=room * 72 + 8,
    )
    ax2 = fig.add_axes(
        [(left_w + 0.8) / width, 1.6 / height, 5.4 / width, 5.4 / height], projection="polar"
    )
    _orient(ax2)
    unit = data["moment_weight_unit"]
    mag, ang = data["unbalance"], data["unbalance_angle_deg"]
    lim = data["balance_limit"]
    rmax = mag if lim is None else max(mag, lim)
    rmax = rmax if rmax > 0 else 1.0
    if lim is not None:
        ax2.plot(
            np.linspace(0, 2 * np.pi, 200), np.full(200, lim), "r--", lw=1,
            label=f"limit {lim:g} {unit}",
        )  # fmt: skip
    drawn = max(mag, 0.3 * rmax)  # a vector far inside the limit is drawn longer
    scale = "" if drawn == mag else " (arrow not to scale)"
    ax2.annotate(
        "",
        xy=(np.deg2rad(ang), drawn),
        xytext=(0, 0),
        arrowprops=dict(arrowstyle="->", color="tab:green", lw=2),
    )
    label = f"|U| = {mag:.3g} {unit} at {ang:.1f} deg{scale}"
    if not scale:
        ax2.text(np.deg2rad(ang), drawn * 1.05, f"{mag:.3g} {unit}", fontsize=8, color="tab:green")
    ax2.plot([], [], color="tab:green", label=f"residual unbalance {label}")
    ax2.set_xticks(np.deg2rad(np.arange(0, 360, 45)))
    ax2.set_xticklabels(["0 deg (slot 1)"] + [f"{d} deg" for d in range(45, 360, 45)], fontsize=7)
    ax2.set_rlim(0, rmax * 1.15)
    ax2.legend(loc="upper left", fontsize=8, bbox_to_anchor=(-0.15, -0.04))
    ax2.set_title(
        f"residual unbalance ({unit}); angle in degrees clockwise from slot 1\n"
        "viewed from the front",
        fontsize=9,
        pad=24,
    )
    fig.savefig(path, dpi=110)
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
        f"recommended order (slot 1 at the reference mark first, clockwise from the front): "
        f"{' '.join(data['order'])}" + ("" if data["complete"] else "  [interrupted: best so far]")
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
            f"{r['p5']:.4f} / {r['p50']:.4f} / {r['p95']:.4f}; "
            f"{'searched order (not recommended)' if data.get('searched') else 'recommendation'}"
            f" at percentile {r['percentile']:.1f}"
        )
    if data.get("worst"):
        lines.append(f"worst balanced order: objective {data['worst']['objective']:.4f}")
    if data.get("optimal") and data["exact"].get("method") == "pruned enumeration":
        lines.append(
            f"proven optimal: all {data['exact']['n_feasible']} distinct orders bounded, "
            f"{data['exact']['n_evaluated']} evaluated"
        )
    elif data.get("optimal"):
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
