"""``patopt campbell``: tuned forward and backward frequencies against rotation speed.

For a rotating cyclic model (``sector_gyroscopic`` given) it solves, at every rotation
speed and nodal diameter ``n = 0..N/2``, the tuned sector's gyroscopic eigenproblem for
the backward wave (``+n``, the one engine order ``+n`` excites) and the forward wave
(``-n``), in the rotating frame, and writes

- ``campbell.csv``: ``omega_rotation, nodal_diameter, family, backward, forward,
  split_percent`` (frequencies in rad/s; the split relative to the pair's mean);
- ``crossings.csv``: every crossing of an engine-order line ``w = |e| Omega`` of
  ``[excitation] engine_orders`` with a family's backward or forward branch of the
  nodal diameter ``e`` excites, in the speed range: ``speed, engine_order,
  nodal_diameter, family, branch, frequency, excited`` (rad/s; ``excited`` is true on
  the wave the engine order forces, see :func:`patopt.models.gyroscopic.
  campbell_crossings`);
- ``campbell.png``: the targeted family's frequencies against speed, one colour per
  nodal diameter (backward solid, forward dashed), with the engine-order lines
  ``w = e * Omega`` of ``[excitation] engine_orders``, the model's own speed and the
  crossings (filled: excited);
- ``interference.png``: the interference (ZZENF / SAFE) diagram: every family's
  backward and forward frequencies against nodal diameter at the top speed, the
  engine orders folded onto nodal diameters ``0..N/2`` (bars: ``|e| Omega`` over the
  speed range) and the crossings.

The files are one output set (:class:`patopt.io.outputs.OutputSet`) with
``campbell.manifest.json`` written last. Ctrl-C stops after the current speed and
commits the finished speeds' tables (no plots) as an incomplete set, never over a
complete one.

Options: ``min_speed`` (default 0), ``max_speed`` (default 1.5 times the model's
speed, or 300 rad/s at rest; with ``[excitation] sweep = "speed"`` both default to its
``speed_range``), ``n_speeds`` (default 31), all rad/s. For ``[model] type =
"rotating_reduced"`` the diagram is the exact source model's (the tuned disc at the
reduced model's speed).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from patopt.config import ConfigError
from patopt.io.files import check_output_directory
from patopt.jobs.patterns_option import commit_set
from patopt.models.gyroscopic import campbell_crossings, campbell_table
from patopt.reports import campbell as campbell_report

__all__ = ["campbell_table", "campbell_crossings", "prepare"]

CROSSING_FIELDS = (
    "speed", "engine_order", "nodal_diameter", "family", "branch", "frequency", "excited",
)  # fmt: skip


def _out_folder(cfg, out_dir) -> Path:
    if out_dir is not None:
        return check_output_directory(Path(out_dir), "--output")
    return check_output_directory(cfg.output_directory, "[output] directory")


def _option(options, name, default, kind, minimum):
    value = options.get(name, default)
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind is int:
        ok = ok and float(value).is_integer()
    if not ok or not np.isfinite(value) or value < minimum:
        raise ConfigError(
            f"campbell {name}: must be {'an integer' if kind is int else 'a number'} "
            f">= {minimum}, got {value!r}"
        )
    return kind(value)


def _write_csv(path, fields, rows):
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(fields))
        writer.writeheader()
        writer.writerows(rows)


def _table(model, speeds, progress, cancel) -> list:
    """campbell_table speed by speed, stopping at the first speed after a cancel."""
    rows = []
    for i, omega in enumerate(speeds):
        if cancel is not None and cancel.is_set():
            break
        rows += campbell_table(model, [omega])
        progress((i + 1) / (len(speeds) + 1), f"speed {i + 1}/{len(speeds)}")
    return rows


def _write_set(outset, rows, crossings, model, eos, span, complete) -> list:
    """campbell.csv and crossings.csv, and the plots when complete; the names written."""
    names = []
    if rows:
        _write_csv(outset.path("campbell.csv"), list(rows[0]), rows)
        names.append("campbell.csv")
    _write_csv(outset.path("crossings.csv"), CROSSING_FIELDS, crossings)
    names.append("crossings.csv")
    if complete:
        campbell_report.plot(rows, model, eos, outset.path("campbell.png"), crossings)
        campbell_report.plot_interference(
            rows, model, eos, span, outset.path("interference.png"), crossings
        )
        names += ["campbell.png", "interference.png"]
    return names


def prepare(cfg, options, base_dir):
    sweep = getattr(cfg.model, "speed_range", None)  # [excitation] sweep = "speed"
    model = getattr(cfg.model, "model", cfg.model) if sweep is not None else cfg.model
    model = getattr(model, "exact", model)  # a rotating reduced model: its exact source's
    if getattr(model, "sector_gyroscopic", None) is None:
        raise ConfigError(
            f"[model] type: campbell needs a rotating cyclic model (sector_gyroscopic), got "
            f'{type(model).__name__}; use type = "coriolis" or give sector_gyroscopic'
        )
    default_min, default_max = (
        0.0,
        (1.5 * model.omega_rotation if model.omega_rotation > 0 else 300.0),
    )
    if sweep is not None and sweep[1] > sweep[0]:
        default_min, default_max = sweep
    max_speed = _option(options, "max_speed", default_max, float, 0.0)
    min_speed = _option(options, "min_speed", default_min, float, 0.0)
    if min_speed >= max_speed:
        raise ConfigError(
            f"campbell min_speed: must be < max_speed = {max_speed:g} rad/s, got {min_speed:g}"
        )
    n_speeds = _option(options, "n_speeds", 31, int, 2)

    def run(job, out_dir, progress, cancel):

        out = _out_folder(cfg, out_dir)  # checked before computing
        speeds = np.linspace(min_speed, max_speed, n_speeds)
        progress(0.0, f"campbell: {n_speeds} speeds x {model.n_blades // 2 + 1} nodal diameters")
        rows = _table(model, speeds, progress, cancel)
        done = len({r["omega_rotation"] for r in rows})
        complete = done == n_speeds
        crossings = campbell_crossings(model, speeds[:done], cfg.engine_orders) if done >= 2 else []
        eos = cfg.engine_orders
        stopped = f"stopped after {done}/{n_speeds} speeds"
        if not complete and done == 0:
            saved = f"nothing ({stopped}); rerun the same command for the whole set"
            return {"complete": False, "saved": saved, "files": []}
        files = []

        def write(outset):
            files.extend(
                _write_set(outset, rows, crossings, model, eos, (min_speed, max_speed), complete)
            )
            return files

        saved = commit_set(cfg, out, "campbell", write, complete=complete, stopped=stopped)
        progress(1.0, f"campbell: saved {saved}")
        at_speed = campbell_table(model, [model.omega_rotation]) if complete else []
        return {
            "model": type(model).__name__,
            "omega_rotation": model.omega_rotation,
            "speeds": speeds[:done].tolist(),
            "files": files,
            "crossings": crossings,
            "at_model_speed": [r for r in at_speed if r["family"] == model.family],
            "complete": complete,
            "saved": saved,
        }

    return run
