"""Commands that need AF gradients a model has not: refused in ``prepare``.

Kept apart from :mod:`patopt.jobs.common` so that :func:`patopt.jobs.prepare` loads only
the models (the config's own imports), not the statistics and search helpers that the
``run``, ``mc`` and ``pareto`` jobs share (``patopt sequence`` starts faster).
"""

from __future__ import annotations

from patopt.config import ConfigError
from patopt.errors import show
from patopt.models.rotating_reduced import RotatingReducedModel
from patopt.models.tracking import SpeedSweep

__all__ = ["check_gradients", "gradient_free", "gradient_uses"]


def gradient_free(model) -> str | None:
    """Why ``model`` has no AF gradients (a speed sweep, a rotating reduced model), or None."""
    if isinstance(model, SpeedSweep):
        return '[excitation] sweep = "speed" (order tracking; gradients need a fixed speed)'
    if isinstance(model, RotatingReducedModel):
        return '[model] type = "rotating_reduced" (gradients need the exact rotating model)'
    return None


def _worst_case_objectives(section, where="[objective]"):
    """``where`` of every ``kind = "worst_case"`` in an ``[objective]`` table (and components)."""
    if not isinstance(section, dict):
        return []
    found = [f"{where} kind"] if section.get("kind") == "worst_case" else []
    for i, c in enumerate(section.get("components") or []):
        found += _worst_case_objectives(c, f"{where} components[{i}]")
    return found


def gradient_uses(command: str, raw: dict, options: dict) -> list:
    """What a command would compute AF gradients for, as ``(field, value, allowed)``."""
    if command == "sensitivity":
        return [("command", "sensitivity", "a fixed-speed exact model (AF gradients)")]
    uses = []
    if command in ("run", "pareto", "study"):
        for where in _worst_case_objectives(raw.get("objective")):
            uses.append((where, "worst_case", '"nominal", "perturbed", "permuted", ...'))
    pattern = raw.get("pattern") if isinstance(raw.get("pattern"), dict) else {}
    if command == "run" and pattern.get("family") == "free":
        uses.append(("[pattern] family", "free", "a pattern family (the free polish is "
                     "gradient-based)"))  # fmt: skip
    study = raw.get("study") if isinstance(raw.get("study"), dict) else {}
    if command == "study" and study.get("worst_case", True) is not False:
        uses.append(("[study] worst_case", study.get("worst_case", True), "false"))
    has_pattern = options.get("deviations") or options.get("patterns") or "pattern" in raw
    if command == "tolerance" and has_pattern:
        uses.append(("tolerance of a pattern", "the worst-case search", "random mode (no "
                     "--deviations and no [pattern]: the Monte-Carlo range search)"))  # fmt: skip
    return uses


def check_gradients(command: str, cfg, options: dict) -> None:
    """Refuse, in ``prepare``, a command that needs AF gradients the model has not.

    A speed sweep and a rotating reduced model have no gradients (sensitivities, the
    worst-case search, the free polish): the command fails before computing, naming the
    key that asks for them and what is allowed instead.
    """
    why = gradient_free(cfg.model)
    if why is None:
        return
    uses = gradient_uses(command, cfg.raw, options)
    if uses:
        where, value, allowed = uses[0]
        raise ConfigError(
            f"{where}: got {show(value)}, which needs AF gradients, and {why} has none; "
            f"allowed: {allowed}"
        )
