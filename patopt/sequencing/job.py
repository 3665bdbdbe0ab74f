"""The ``sequence`` command: config validation, the job, and its output files.

Reads ``[sequence]`` (keys: ``nominal_frequency``, ``moment_weight_unit``,
``balance_limit``, ``disc_unbalance``, ``frequency_uncertainty``,
``moment_weight_uncertainty``, ``seed``, ``effort``, ``worst``) and ``[objective]``
(``kind = "nominal"`` or ``"perturbed"``; a perturbed objective's range is
``frequency_uncertainty``), and writes into the output directory:

- ``sequence.csv``: the build sheet ``slot, serial, deviation, moment_weight``;
- ``sequence.json``: the :class:`~patopt.sequencing.search.SequenceResult`;
- ``sequence.md``: the build sheet and the figures in Markdown;
- ``sequence.png``: a polar plot of the disc (deviation per slot; the unbalance vector
  and the limit circle).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import ConfigError, is_int, is_number
from ..jobs import register_command, resolve

__all__ = ["SequenceSettings", "parse_sequence", "sequence_objective", "UNITS", "write_outputs"]

#: Moment-weight units ``[sequence] moment_weight_unit`` accepts (labels only).
UNITS = ("g*mm", "g*cm", "g*in", "oz*in")

_KEYS = (
    "nominal_frequency",
    "moment_weight_unit",
    "balance_limit",
    "disc_unbalance",
    "frequency_uncertainty",
    "moment_weight_uncertainty",
    "seed",
    "effort",
    "worst",
)


@dataclass(frozen=True)
class SequenceSettings:
    """A validated ``[sequence]`` table (see the module docstring)."""

    nominal_frequency: float | None = None
    moment_weight_unit: str = "g*mm"
    balance_limit: float | None = None
    disc_unbalance: tuple = (0.0, 0.0)
    frequency_uncertainty: float | None = None
    moment_weight_uncertainty: float = 0.0
    seed: int = 0
    effort: float = 1.0
    worst: bool = False


def parse_sequence(section) -> SequenceSettings:
    """Validate ``[sequence]``; raise ConfigError naming the key, the value and what is allowed."""
    if section is None:
        section = {}
    if not isinstance(section, dict):
        raise ConfigError("[sequence]: must be a table")
    for key in section:
        if key not in _KEYS:
            raise ConfigError(f"[sequence] {key}: unknown key; allowed: {', '.join(_KEYS)}")
    s = section

    def need(key, ok, what):
        if key in s and not ok(s[key]):
            raise ConfigError(f"[sequence] {key}: must be {what}, got {s[key]!r}")

    need("nominal_frequency", lambda v: is_number(v) and v > 0, "a number > 0")
    need("moment_weight_unit", lambda v: v in UNITS, "one of " + ", ".join(f'"{u}"' for u in UNITS))
    need("balance_limit", lambda v: is_number(v) and v >= 0, "a number >= 0 (moment-weight unit)")
    need(
        "disc_unbalance",
        lambda v: (
            isinstance(v, list) and len(v) == 2 and all(is_number(x) for x in v) and v[0] >= 0
        ),
        "[magnitude >= 0, angle_deg]",
    )
    need("frequency_uncertainty", lambda v: is_number(v) and 0 <= v < 1, "a number in [0, 1)")
    need("moment_weight_uncertainty", lambda v: is_number(v) and 0 <= v < 1, "a number in [0, 1)")
    need("seed", lambda v: is_int(v, 0), "an integer >= 0")
    need("effort", lambda v: is_number(v) and v > 0, "a number > 0")
    need("worst", lambda v: isinstance(v, bool), "true or false")
    return SequenceSettings(
        nominal_frequency=s.get("nominal_frequency"),
        moment_weight_unit=s.get("moment_weight_unit", "g*mm"),
        balance_limit=None if "balance_limit" not in s else float(s["balance_limit"]),
        disc_unbalance=tuple(float(x) for x in s.get("disc_unbalance", (0.0, 0.0))),
        frequency_uncertainty=s.get("frequency_uncertainty"),
        moment_weight_uncertainty=float(s.get("moment_weight_uncertainty", 0.0)),
        seed=int(s.get("seed", 0)),
        effort=float(s.get("effort", 1.0)),
        worst=bool(s.get("worst", False)),
    )


def sequence_objective(section, settings: SequenceSettings):
    """The response objective from ``[objective]``: nominal, or perturbed with the range
    ``[sequence] frequency_uncertainty`` (a different ``[objective] range`` is an error)."""
    from ..search.space import parse_objective

    section = {"kind": "perturbed"} if section is None else section
    if not isinstance(section, dict):
        raise ConfigError("[objective]: must be a table")
    kind = section.get("kind", "perturbed")
    if kind not in ("nominal", "perturbed"):
        raise ConfigError(
            f"[objective] kind: got {kind!r}; allowed for sequencing: 'nominal', 'perturbed'"
        )
    u = settings.frequency_uncertainty
    if kind == "nominal" and u is not None:
        raise ConfigError(
            f"[sequence] frequency_uncertainty: {u!r} needs [objective] kind = 'perturbed' "
            "(a nominal objective has no perturbation range)"
        )
    section = dict(section)
    if kind == "perturbed" and u is not None:
        if "range" in section and section["range"] != u:
            raise ConfigError(
                f"[objective] range: {section['range']!r} differs from [sequence] "
                f"frequency_uncertainty = {u!r}; give the range in one place "
                "(frequency_uncertainty sets it)"
            )
        section["range"] = u
    return parse_objective(section, default_seed=settings.seed)


def _check_limit(blades, settings):
    """The balance limit is reachable (fast balance-only search), else ConfigError."""
    from .balance import balance_search, weight_margin

    lim = settings.balance_limit
    if lim is None:
        return
    if blades.moment_weights is None:
        raise ConfigError(f"[sequence] balance_limit: {blades.source} has no moment_weight column")
    margin = weight_margin(blades.weights, settings.moment_weight_uncertainty)
    unit = settings.moment_weight_unit
    if lim - margin <= 0:
        raise ConfigError(
            f"[sequence] balance_limit: {lim:g} {unit} is unreachable: the moment-weight "
            f"uncertainty alone needs a margin of {margin:.4g} {unit}"
        )
    n = blades.n_blades
    fixed = blades.fixed_slots
    movable = np.ones(n, bool)
    movable[fixed[fixed >= 0]] = False
    base = np.full(n, -1)
    base[fixed[fixed >= 0]] = np.flatnonzero(fixed >= 0)
    base[movable] = np.flatnonzero(fixed < 0)
    mag, ang = settings.disc_unbalance
    disc = mag * np.exp(1j * np.deg2rad(ang))
    _, best = balance_search(blades.weights, base, disc, movable, restarts=8, seed=0)
    if best > lim - margin:
        raise ConfigError(
            f"[sequence] balance_limit: {lim:g} {unit} is unreachable for {blades.source}: the "
            f"best balanced order found has |U| = {best:.4g} {unit}"
            + (f" (and the weight-uncertainty margin is {margin:.4g})" if margin else "")
        )


@register_command("sequence")
def _sequence(cfg, options, base_dir):
    from .blades import read_blades

    settings = parse_sequence(cfg.raw.get("sequence"))
    objective = sequence_objective(cfg.raw.get("objective"), settings)
    if not options.get("blades"):
        raise ConfigError("--blades: missing (the measured blade CSV)")
    blades = read_blades(
        resolve(base_dir, options["blades"]),
        cfg.model.n_blades,
        nominal_frequency=settings.nominal_frequency,
    )
    worst = bool(options.get("worst")) or settings.worst
    spares = None
    if options.get("spares"):
        from .replace import check_replace, read_spares

        spares = read_spares(resolve(base_dir, options["spares"]), blades, settings)
        check_replace(blades, spares, settings)
    else:
        _check_limit(blades, settings)

    def run(job, out_dir, progress, cancel):
        from ..io import write_json_atomic

        out = Path(out_dir) if out_dir is not None else job.config.output_directory
        common = dict(
            objective=objective,
            band=cfg.band,
            balance_limit=settings.balance_limit,
            disc_unbalance=settings.disc_unbalance,
            moment_weight_uncertainty=settings.moment_weight_uncertainty,
            seed=settings.seed,
            effort=settings.effort,
            moment_weight_unit=settings.moment_weight_unit,
            progress=progress,
            cancel=cancel,
        )
        if spares is not None:
            from .replace import replace

            result = replace(cfg.model, blades, spares, cfg.engine_orders, **common)
        else:
            from .search import sequence

            result = sequence(cfg.model, blades, cfg.engine_orders, worst=worst, **common)
        data = result.to_dict()
        data["config"] = str(cfg.path) if cfg.path is not None else None
        data["blades"] = str(options["blades"])
        out.mkdir(parents=True, exist_ok=True)
        write_outputs(out, data, blades)
        write_json_atomic(out / "sequence.json", data)
        progress(1.0, f"sequence: wrote {out}")
        return data

    return run


def _build_sheet(data) -> list:
    n = len(data["order"])
    return [
        (j, s, d, w, 360.0 * j / n)
        for j, (s, d, w) in enumerate(
            zip(data["order"], data["deviations"], data["moment_weights"])
        )
    ]


def write_outputs(out: Path, data: dict, blades) -> None:
    """sequence.csv, sequence.md and sequence.png (sequence.json is written by the job)."""
    from ..io import write_text_atomic

    rows = _build_sheet(data)
    csv = ["slot,serial,deviation,moment_weight"]
    csv += [f"{j},{s},{d:.8g},{w:.8g}" for j, s, d, w, _ in rows]
    write_text_atomic(out / "sequence.csv", "\n".join(csv) + "\n")
    write_text_atomic(out / "sequence.md", markdown(data))
    plot(out / "sequence.png", data)


def _fig_line(name, f, unit):
    if f is None:
        return f"| {name} | - | - | - |"
    nom = ", ".join(f"{e}EO {v:.3f}" for e, v in f["nominal_amplification"].items())
    return f"| {name} | {f['objective']:.4f} | {nom} | {f['unbalance']:.4g} |"


def markdown(data) -> str:
    """The Markdown build sheet."""
    unit = data["moment_weight_unit"]
    lim = data["balance_limit"]
    lines = [
        "# Blade-assembly build sheet",
        "",
        f"- blades: `{data.get('blades')}`; config: `{data.get('config')}`",
        f"- objective: {data['objective_name']} (max over EOs "
        f"{', '.join(str(e) for e in data['engine_orders'])})",
        f"- balance limit: {'none' if lim is None else f'{lim:g} {unit}'}; residual unbalance "
        f"{data['unbalance']:.4g} {unit} at {data['unbalance_angle_deg']:.1f} deg",
        f"- symmetries exploited: {', '.join(data['symmetries']) or 'none'}; "
        f"{data['evaluations']} distinct orders evaluated; seed {data['seed']}, "
        f"effort {data['effort']:g}" + ("" if data["complete"] else "; **search interrupted**"),
        "",
        "| slot | angle (deg) | serial | deviation (%) | moment weight (" + unit + ") |",
        "|---:|---:|---|---:|---:|",
    ]
    for j, s, d, w, a in _build_sheet(data):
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
    return lines
