"""Measured blade sets: reading, validation and canonical order.

A blade CSV has one row per blade and the columns

- ``serial`` (text, unique),
- ``frequency`` (blade-alone natural frequency, any unit) or ``deviation`` (a fraction:
  0.02 is +2 %),
- optional ``moment_weight`` (the blade's measured static moment weight, in the
  ``[sequence] moment_weight_unit``),
- optional ``fixed_slot`` (an integer slot 0..N-1 for a blade that is already installed
  or must go in that slot; empty for a free blade).

Blank lines and lines starting with ``#`` are skipped. Every problem raises a
:class:`~patopt.config.ConfigError` whose one line names the file, the line, the column
and the value. The blades are canonicalised by sorting them by serial, so the row
order of the file cannot change any result (only the ``as_listed`` baseline, which is
the file's order by definition).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from patopt.errors import ConfigError

__all__ = ["BladeSet", "read_blades", "blade_set", "COLUMNS"]

#: Columns a blade CSV may hold.
COLUMNS = ("serial", "frequency", "deviation", "moment_weight", "fixed_slot")
#: The largest moment weight read: a fan blade is about 1e5-1e7 g*mm; beyond this the
#: unbalance sums lose every digit (1e308 overflowed).
MAX_MOMENT_WEIGHT = 1e15


@dataclass(frozen=True, eq=False)
class BladeSet:
    """A measured blade set in canonical (serial) order.

    Attributes
    ----------
    serials : tuple of str, length N
        Sorted.
    deviations : ndarray, shape (N,)
        Blade-alone frequency deviations (fractions).
    moment_weights : ndarray, shape (N,) or None
        Moment weights (the config's unit); None when the file has none.
    fixed_slots : ndarray of int, shape (N,)
        The slot each blade is fixed to, -1 for a free blade.
    listed_order : ndarray of int, shape (N,)
        The file's row order as blade indices (the ``as_listed`` arrangement: row r
        goes in slot r).
    frequencies : ndarray, shape (N,) or None
        The measured frequencies, when given.
    nominal_frequency : float or None
        The frequency the deviations are relative to.
    source : str
        The file name (or ``"<table>"``).
    """

    serials: tuple
    deviations: np.ndarray
    moment_weights: np.ndarray | None
    fixed_slots: np.ndarray
    listed_order: np.ndarray
    frequencies: np.ndarray | None = None
    nominal_frequency: float | None = None
    source: str = "<table>"

    @property
    def n_blades(self) -> int:
        """Number of blades N."""
        return len(self.serials)

    @property
    def weights(self) -> np.ndarray:
        """Moment weights, zeros when none were given, shape (N,)."""
        if self.moment_weights is None:
            return np.zeros(self.n_blades)
        return self.moment_weights

    def index(self, serial: str) -> int:
        """The canonical index of a serial."""
        return self.serials.index(serial)


def _number(text, where, value_kind="a number"):
    try:
        v = float(text)
    except ValueError:
        raise ConfigError(f"{where}: {text!r} is not {value_kind}") from None
    if not math.isfinite(v):
        raise ConfigError(f"{where}: {text!r} is not a finite number")
    return v


def _check_columns(rows, n_blades, source):
    """The value column ("frequency" or "deviation"); ConfigError for a bad header."""
    if not rows:
        raise ConfigError(f"{source}: no blades (need a header line and one row per blade)")
    columns = list(rows[0][1])
    has_f, has_d = "frequency" in columns, "deviation" in columns
    if has_f and has_d:
        raise ConfigError(f"{source}: give a frequency or a deviation column, not both")
    if "serial" not in columns or not (has_f or has_d):
        need = "serial" if "serial" not in columns else "frequency or deviation"
        raise ConfigError(
            f"{source}: missing column {need!r} (columns: {', '.join(columns)}); a blade CSV "
            "needs serial and frequency or deviation, optional moment_weight and fixed_slot"
        )
    if n_blades is not None and len(rows) != n_blades:
        raise ConfigError(f"{source}: {len(rows)} blades, but the model has n_blades = {n_blades}")
    return "frequency" if has_f else "deviation"


def _fixed_slot(cell, where, n, slot_owner, serial, line):
    """The fixed slot of one row (-1 when empty), checked against the slots taken."""
    if not cell:
        return -1
    try:
        slot = int(cell)
    except ValueError:
        raise ConfigError(
            f"{where}, column fixed_slot: {cell!r} is not an integer slot (or empty)"
        ) from None
    if not 0 <= slot < n:
        raise ConfigError(
            f"{where}, column fixed_slot: {slot} is out of range; slots are 0..{n - 1}"
        )
    if slot in slot_owner:
        other, other_line = slot_owner[slot]
        raise ConfigError(
            f"{where}, column fixed_slot: slot {slot} is already taken by serial "
            f"{other!r} (line {other_line})"
        )
    slot_owner[slot] = (serial, line)
    return slot


def _parse_rows(rows, value_col, source):
    """Per row: the value, the moment weight (or None) and the fixed slot, checked."""
    n = len(rows)
    serial_line, slot_owner = {}, {}
    values, weights, slots = [], [], []
    has_w = "moment_weight" in rows[0][1]
    for line, row in rows:
        where = f"{source} line {line}"
        serial = (row.get("serial") or "").strip()
        if not serial:
            raise ConfigError(f"{where}, column serial: empty serial")
        if serial in serial_line:
            raise ConfigError(
                f"{where}, column serial: duplicate serial {serial!r} "
                f"(also on line {serial_line[serial]})"
            )
        serial_line[serial] = line
        v = _number((row.get(value_col) or "").strip(), f"{where}, column {value_col}")
        if value_col == "frequency" and v <= 0:
            raise ConfigError(f"{where}, column frequency: must be > 0, got {v!r}")
        if value_col == "deviation" and v <= -1:
            raise ConfigError(f"{where}, column deviation: must be > -1 (a fraction), got {v!r}")
        values.append(v)
        if has_w:
            w = _number((row.get("moment_weight") or "").strip(), f"{where}, column moment_weight")
            if not 0 <= w <= MAX_MOMENT_WEIGHT:
                raise ConfigError(
                    f"{where}, column moment_weight: must be in [0, {MAX_MOMENT_WEIGHT:g}] (a "
                    f"static moment in [sequence] moment_weight_unit), got {w!r}"
                )
            weights.append(w)
        cell = (row.get("fixed_slot") or "").strip()
        slots.append(_fixed_slot(cell, where, n, slot_owner, serial, line))
    return values, weights, slots


def blade_set(
    rows,
    n_blades: int | None = None,
    *,
    nominal_frequency: float | None = None,
    source: str = "<table>",
) -> BladeSet:
    """A validated :class:`BladeSet` from rows of text cells.

    Parameters
    ----------
    rows : sequence of (line_number, dict of column -> str)
        The data rows, with the line number each came from (for the messages).
    n_blades : int, optional
        The model's N; a different count is an error.
    nominal_frequency : float, optional
        Frequencies become deviations ``f / nominal_frequency - 1``; default: the mean
        frequency of the set.
    source : str
        Names the file in the messages.
    """
    rows = list(rows)
    value_col = _check_columns(rows, n_blades, source)
    has_f = value_col == "frequency"
    n = len(rows)
    values, weights, slots = _parse_rows(rows, value_col, source)
    listed = [r[1]["serial"].strip() for r in rows]
    order = sorted(range(n), key=lambda i: listed[i])
    serials = tuple(listed[i] for i in order)
    vals = np.array(values, dtype=float)[order]
    freqs = None
    if has_f:
        freqs = vals
        if nominal_frequency is None:
            # a canonical sum (sorted by serial): the mean cannot depend on the row order
            nominal_frequency = float(math.fsum(freqs) / n)
        devs = freqs / nominal_frequency - 1.0
    else:
        devs = vals
    mw = np.array(weights, dtype=float)[order] if weights else None
    rank = {s: i for i, s in enumerate(serials)}
    return BladeSet(
        serials=serials,
        deviations=devs,
        moment_weights=mw,
        fixed_slots=np.array(slots, dtype=int)[order],
        listed_order=np.array([rank[s] for s in listed], dtype=int),
        frequencies=freqs,
        nominal_frequency=nominal_frequency if has_f else None,
        source=source,
    )


def read_blades(path, n_blades: int | None = None, *, nominal_frequency=None) -> BladeSet:
    """Read and validate a blade CSV (see the module docstring for the columns).

    Parameters
    ----------
    path : str or pathlib.Path
    n_blades : int, optional
        The model's N; a different number of rows is an error.
    nominal_frequency : float, optional
        Reference for frequencies (default: the set's mean frequency).

    Returns
    -------
    BladeSet

    Raises
    ------
    ConfigError
        One line naming the file, line, column and value.
    """
    path = Path(path)
    source = path.name
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"blade file {str(path)!r}: cannot read it ({exc.strerror})") from None
    lines = [
        (i, line)
        for i, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not lines:
        raise ConfigError(f"{source}: empty (need a header line and one row per blade)")
    reader = csv.reader([line for _, line in lines])
    parsed = list(reader)
    header = [h.strip() for h in parsed[0]]
    for h in header:
        if h not in COLUMNS:
            raise ConfigError(
                f"{source} line {lines[0][0]}: unknown column {h!r}; allowed: {', '.join(COLUMNS)}"
            )
    if len(set(header)) != len(header):
        raise ConfigError(f"{source} line {lines[0][0]}: a column is named twice ({header})")
    rows = []
    for (line_no, _), cells in zip(lines[1:], parsed[1:]):
        if len(cells) != len(header):
            raise ConfigError(
                f"{source} line {line_no}: {len(cells)} cells, the header has {len(header)} "
                f"({', '.join(header)})"
            )
        rows.append((line_no, dict(zip(header, cells))))
    if not rows:
        raise ConfigError(f"{source}: no blades (only a header line)")
    if "serial" not in header:
        raise ConfigError(
            f"{source}: missing column 'serial' (columns: {', '.join(header)}); a blade CSV "
            "needs serial and frequency or deviation, optional moment_weight and fixed_slot"
        )
    return blade_set(rows, n_blades, nominal_frequency=nominal_frequency, source=source)
