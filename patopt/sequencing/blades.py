"""Measured blade sets: reading, validation and canonical order.

A blade CSV has one row per blade and the columns

- ``serial`` (text, unique),
- ``frequency`` (blade-alone natural frequency, any unit) or ``deviation`` (a fraction:
  0.02 is +2 %),
- optional ``moment_weight`` (the blade's measured static moment weight, in the
  ``[sequence] moment_weight_unit``),
- optional ``fixed_slot`` (an integer slot 1..N for a blade that is already installed
  or must go in that slot; empty for a free blade). Slots are numbered as on every
  output: slot 1 at the reference mark at the top, counted clockwise viewed from the
  front of the engine (looking aft).

The file is read through the file resolver (:func:`patopt.io.resolver.resolver_for`:
regular files only, a size limit, the job folder in the service) and must be UTF-8, with
or without a byte-order mark. Blank lines and lines starting with ``#`` are skipped.
Control characters (NUL, tab, carriage return, ...) in a cell are refused. Every problem
raises a :class:`~patopt.config.ConfigError` whose one line names the file, the line and
the column (and, outside the service, the value: in the service no message quotes a
file's content).

:func:`check_plausible` then refuses data that is most likely a unit mix-up (see its
docstring) unless ``[sequence] accept_outliers = true``. The blades are canonicalised
by sorting them by serial, so the row order of the file cannot change any result (only
the ``as_listed`` baseline, which is the file's order by definition).
"""

from __future__ import annotations

import csv
import math
import unicodedata
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from patopt.errors import ConfigError
from patopt.io.resolver import current_sandbox, resolver_for

__all__ = [
    "BladeSet",
    "read_blades",
    "blade_set",
    "check_plausible",
    "check_weights",
    "COLUMNS",
    "OUTLIER",
    "MAX_DEVIATION",
]

#: Columns a blade CSV may hold.
COLUMNS = ("serial", "frequency", "deviation", "moment_weight", "fixed_slot")
#: The largest moment weight read: a fan blade is about 1e5-1e7 g*mm; beyond this the
#: unbalance sums lose every digit (1e308 overflowed).
MAX_MOMENT_WEIGHT = 1e15
#: A blade frequency further than this fraction from the set's median is refused as a
#: likely unit mix-up (unless ``[sequence] accept_outliers``).
OUTLIER = 0.20
#: The largest plausible absolute deviation (a fraction): beyond it, likely percent or a
#: typo.
MAX_DEVIATION = 0.50
#: A balance limit this many times larger than any order's unbalance (or smaller than
#: the best found) is a likely unit mix-up of the weights or of the limit.
ORDERS_OF_MAGNITUDE = 100.0
#: What the plausibility messages end with.
ACCEPT = "if the data are right, set [sequence] accept_outliers = true"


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
    lines : tuple of int or None
        The line of the file each blade (canonical order) was read from.
    """

    serials: tuple
    deviations: np.ndarray
    moment_weights: np.ndarray | None
    fixed_slots: np.ndarray
    listed_order: np.ndarray
    frequencies: np.ndarray | None = None
    nominal_frequency: float | None = None
    source: str = "<table>"
    lines: tuple | None = None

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


def _q(text) -> str:
    """A cell as a message may quote it: never in the service (no file content in any
    response), shortened elsewhere."""
    if current_sandbox() is not None:
        return "the cell"
    text = str(text)
    return repr(text if len(text) <= 40 else text[:37] + "...")


def _number(text, where, value_kind="a number"):
    try:
        v = float(text)
    except ValueError:
        raise ConfigError(f"{where}: {_q(text)} is not {value_kind}") from None
    if not math.isfinite(v):
        raise ConfigError(f"{where}: {_q(text)} is not a finite number")
    return v


def _control(text) -> int:
    """The index of the first control character in ``text`` (-1: none)."""
    for i, ch in enumerate(text):
        if unicodedata.category(ch) in ("Cc", "Cs", "Zl", "Zp") or ch == "\ufeff":
            return i
    return -1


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
            f"{source}: missing column {need!r} (columns: {_q(', '.join(columns))}); a blade CSV "
            "needs serial and frequency or deviation, optional moment_weight and fixed_slot"
        )
    if n_blades is not None and len(rows) != n_blades:
        raise ConfigError(f"{source}: {len(rows)} blades, but the model has n_blades = {n_blades}")
    return "frequency" if has_f else "deviation"


def _fixed_slot(cell, where, n, slot_owner, serial, line):
    """The fixed slot of one row as an index 0..N-1 (-1 when empty); the file numbers
    slots 1..N. Checked against the slots taken."""
    if not cell:
        return -1
    try:
        slot = int(cell)
    except ValueError:
        raise ConfigError(
            f"{where}, column fixed_slot: {_q(cell)} is not an integer slot (or empty)"
        ) from None
    if not 1 <= slot <= n:
        raise ConfigError(
            f"{where}, column fixed_slot: {slot} is out of range; slots are 1..{n} (slot 1 at "
            "the reference mark, clockwise viewed from the front)"
        )
    if slot in slot_owner:
        other, other_line = slot_owner[slot]
        raise ConfigError(
            f"{where}, column fixed_slot: slot {slot} is already taken by serial "
            f"{_q(other)} (line {other_line})"
        )
    slot_owner[slot] = (serial, line)
    return slot - 1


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
                f"{where}, column serial: duplicate serial {_q(serial)} "
                f"(also on line {serial_line[serial]})"
            )
        serial_line[serial] = line
        v = _number((row.get(value_col) or "").strip(), f"{where}, column {value_col}")
        if value_col == "frequency" and v <= 0:
            raise ConfigError(f"{where}, column frequency: must be > 0, got {_q(v)}")
        if value_col == "deviation" and v <= -1:
            raise ConfigError(
                f"{where}, column deviation: must be > -1 (a fraction: -0.01 for -1 %; "
                f"percent given?), got {_q(v)}"
            )
        values.append(v)
        if has_w:
            w = _number((row.get("moment_weight") or "").strip(), f"{where}, column moment_weight")
            if not 0 <= w <= MAX_MOMENT_WEIGHT:
                raise ConfigError(
                    f"{where}, column moment_weight: must be in [0, {MAX_MOMENT_WEIGHT:g}] (a "
                    f"static moment in [sequence] moment_weight_unit), got {_q(w)}"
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
    reference: BladeSet | None = None,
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
        frequency of the set. Given with a deviation column it is an error (which of the
        two is meant is unclear).
    source : str
        Names the file in the messages.
    reference : BladeSet, optional
        The disc these blades are spares for: they must be given the same way (both
        frequencies or both deviations), and frequencies are measured against the
        disc's reference frequency, never the spares' own mean.
    """
    rows = list(rows)
    value_col = _check_columns(rows, n_blades, source)
    has_f = value_col == "frequency"
    first = rows[0][0]
    if reference is not None:
        _check_reference(reference, has_f, source, first)
        nominal_frequency = reference.nominal_frequency
    if nominal_frequency is not None and not has_f:
        raise ConfigError(
            f"{source} line {first}, column deviation: [sequence] nominal_frequency = "
            f"{nominal_frequency:g} is given, but the file gives deviations (already relative "
            "to a nominal); give a frequency column or drop nominal_frequency"
        )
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
        lines=tuple(int(rows[i][0]) for i in order),
    )


def _check_reference(disc: BladeSet, has_f: bool, source: str, line: int) -> None:
    """Spares given the way the disc's blades are (frequencies or deviations)."""
    disc_f = disc.frequencies is not None
    if has_f == disc_f:
        return
    if has_f:
        raise ConfigError(
            f"{source} line {line}, column frequency: the spares give frequencies but the "
            f"disc's blades ({disc.source}) give deviations, so there is no common reference "
            "(the spares' own mean would be used); give the spares as deviations from the "
            "disc's nominal, or both files as frequencies"
        )
    raise ConfigError(
        f"{source} line {line}, column deviation: the spares give deviations but the disc's "
        f"blades ({disc.source}) give frequencies; give the spares' measured frequencies so "
        "they are measured against the disc's reference"
    )


def _decode(data: bytes, source: str, where: str) -> str:
    """UTF-8 text (a byte-order mark is dropped); another encoding names the file."""
    utf16 = data[:2] in (b"\xff\xfe", b"\xfe\xff") or (
        len(data) >= 4 and (data[1] == data[3] == 0 or data[0] == data[2] == 0)
    )
    if utf16:
        raise ConfigError(
            f"{where}: file {source!r} is UTF-16 text; expected UTF-8 (with or without a "
            "byte-order mark): save the blade CSV as UTF-8"
        )
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{where}: file {source!r} is not UTF-8 (byte {exc.start}: Latin-1 or "
            "Windows-1252?); expected UTF-8, with or without a byte-order mark: save the "
            "blade CSV as UTF-8"
        ) from None


def _lines(text: str):
    """(line number, line) of the lines that hold data (not blank, not ``#``)."""
    out = []
    for i, line in enumerate(text.split("\n"), start=1):
        if line.endswith("\r"):
            line = line[:-1]
        if line.strip() and not line.lstrip().startswith("#"):
            out.append((i, line))
    return out


def _check_raw(source, lines) -> None:
    """Control characters anywhere in the data lines, before the CSV parser sees them
    (a carriage return inside a line would stop it); the column counted by commas."""
    names = None
    for line_no, line in lines:
        k = _control(line)
        if names is None:
            names = [h.strip() for h in line.split(",")]
        if k >= 0:
            col = line[:k].count(",")
            name = names[col] if line_no != lines[0][0] and col < len(names) else col + 1
            raise ConfigError(
                f"{source} line {line_no}, column {name}: a control character "
                f"(U+{ord(line[k]):04X}) in the cell; serials and numbers must be printable text"
            )


def _check_cells(source, line_no, header, cells) -> None:
    for name, cell in zip(header, cells):
        k = _control(cell)
        if k >= 0:
            raise ConfigError(
                f"{source} line {line_no}, column {name}: a control character "
                f"(U+{ord(cell[k]):04X}) in the cell; serials and numbers must be printable text"
            )


def read_blades(
    path,
    n_blades: int | None = None,
    *,
    nominal_frequency=None,
    base=None,
    where: str = "blade file",
    reference: BladeSet | None = None,
) -> BladeSet:
    """Read and validate a blade CSV (see the module docstring for the columns).

    Parameters
    ----------
    path : str or pathlib.Path
        The file, relative to ``base`` (or absolute, outside the service).
    n_blades : int, optional
        The model's N; a different number of rows is an error.
    nominal_frequency : float, optional
        Reference for frequencies (default: the set's mean frequency).
    base : path or FileResolver, optional
        What relative names resolve against (default: the working directory); read
        through :func:`patopt.io.resolver.resolver_for`.
    where : str
        The option or key naming the file, for messages (``--blades``).
    reference : BladeSet, optional
        The disc, when these are its spares (see :func:`blade_set`).

    Returns
    -------
    BladeSet

    Raises
    ------
    ConfigError
        One line naming the file, line and column.
    """
    resolver = resolver_for(base)
    real = resolver.path(path, where)
    source = Path(real).name
    text = _decode(resolver.read_bytes(path, where), source, where)
    lines = _lines(text)
    if not lines:
        raise ConfigError(f"{source}: empty (need a header line and one row per blade)")
    _check_raw(source, lines)
    try:
        parsed = list(csv.reader([line for _, line in lines], strict=True))
    except csv.Error as exc:
        raise ConfigError(f"{source}: not a valid CSV file ({exc})") from None
    header = [h.strip() for h in parsed[0]]
    _check_cells(source, lines[0][0], [f"{k + 1}" for k in range(len(header))], parsed[0])
    for h in header:
        if h not in COLUMNS:
            raise ConfigError(
                f"{source} line {lines[0][0]}: unknown column {_q(h)}; allowed: "
                f"{', '.join(COLUMNS)}"
            )
    if len(set(header)) != len(header):
        raise ConfigError(f"{source} line {lines[0][0]}: a column is named twice")
    rows = []
    for (line_no, _), cells in zip(lines[1:], parsed[1:]):
        if len(cells) != len(header):
            raise ConfigError(
                f"{source} line {line_no}: {len(cells)} cells, the header has {len(header)} "
                f"({', '.join(header)})"
            )
        _check_cells(source, line_no, header, cells)
        rows.append((line_no, dict(zip(header, cells))))
    if not rows:
        raise ConfigError(f"{source}: no blades (only a header line)")
    if "serial" not in header:
        raise ConfigError(
            f"{source}: missing column 'serial' (columns: {', '.join(header)}); a blade CSV "
            "needs serial and frequency or deviation, optional moment_weight and fixed_slot"
        )
    return blade_set(
        rows, n_blades, nominal_frequency=nominal_frequency, source=source, reference=reference
    )


# -- plausibility -------------------------------------------------------------------------


def _cause(ratio: float) -> str:
    """The likely unit mix-up behind a frequency ``ratio`` times the set's median."""
    for factor, up, down in (
        (1000.0, "kHz among Hz?", "Hz among kHz?"),
        (2 * math.pi, "rad/s among Hz?", "Hz among rad/s?"),
        (60.0, "cycles per minute among Hz?", "Hz among cycles per minute?"),
    ):
        if abs(math.log(ratio / factor)) < math.log(1.15):
            return f"{up} (about {factor:.4g} times the median)"
        if abs(math.log(ratio * factor)) < math.log(1.15):
            return f"{down} (about 1/{factor:.4g} of the median)"
    return "a typo, or a blade of another stage or mode?"


def _at(blades: BladeSet, i: int, column: str) -> str:
    line = "" if blades.lines is None else f" line {blades.lines[i]}"
    return f"{blades.source}{line}, column {column}"


def check_plausible(blades: BladeSet, reference: BladeSet | None = None) -> None:
    """Refuse blade data that is most likely a unit mix-up.

    - a frequency more than :data:`OUTLIER` (20 %) from the set's median (for spares:
      the disc's median), with the likely cause by its ratio (about 1000: kHz among Hz;
      about 2 pi: rad/s among Hz; about 60: cycles per minute);
    - a deviation beyond +-50 % (:data:`MAX_DEVIATION`), or every nonzero absolute
      deviation between 0.5 and 50 (likely percent: 1.0 for 1 %);
    - deviations from ``[sequence] nominal_frequency`` beyond +-50 % (nominal_frequency
      in another unit?).

    Parameters
    ----------
    blades : BladeSet
    reference : BladeSet, optional
        The disc when ``blades`` are its spares.

    Raises
    ------
    ConfigError
        Naming the file, line and column and the likely cause; ends with how to accept
        the data (``[sequence] accept_outliers = true``).
    """
    if blades.frequencies is not None:
        ref = reference if reference is not None and reference.frequencies is not None else blades
        med = float(np.median(ref.frequencies))
        ratio = blades.frequencies / med
        i = int(np.argmax(np.abs(np.log(ratio))))
        if abs(ratio[i] - 1) > OUTLIER:
            whose = "the disc's median" if ref is not blades else "the set's median"
            raise ConfigError(
                f"{_at(blades, i, 'frequency')}: {blades.frequencies[i]:g} is "
                f"{100 * (ratio[i] - 1):+.0f} % from {whose} {med:g} (more than "
                f"{100 * OUTLIER:g} %): {_cause(float(ratio[i]))}; {ACCEPT}"
            )
        i = int(np.argmax(np.abs(blades.deviations)))
        if abs(blades.deviations[i]) > MAX_DEVIATION:
            raise ConfigError(
                f"{_at(blades, i, 'frequency')}: {blades.frequencies[i]:g} is "
                f"{100 * blades.deviations[i]:+.0f} % from [sequence] nominal_frequency = "
                f"{blades.nominal_frequency:g}: nominal_frequency in another unit?; {ACCEPT}"
            )
        return
    d = blades.deviations
    mag = np.abs(d)
    nonzero = mag[mag > 0]
    if nonzero.size and np.all((nonzero >= 0.5) & (nonzero <= 50)):
        i = int(np.flatnonzero(mag > 0)[0])
        raise ConfigError(
            f"{_at(blades, i, 'deviation')}: {d[i]:g} and every other deviation are between "
            "0.5 and 50 in size: likely percent (1.0 for 1 %); give fractions (0.01 for "
            f"1 %); {ACCEPT}"
        )
    i = int(np.argmax(mag))
    if mag[i] > MAX_DEVIATION:
        raise ConfigError(
            f"{_at(blades, i, 'deviation')}: {d[i]:g} is beyond +-{MAX_DEVIATION:g} (a "
            f"fraction: +-{100 * MAX_DEVIATION:g} %): percent, or a typo?; {ACCEPT}"
        )
    rel = (1 + d) / (1 + float(np.median(d)))
    i = int(np.argmax(np.abs(np.log(rel))))
    if abs(rel[i] - 1) > OUTLIER:
        raise ConfigError(
            f"{_at(blades, i, 'deviation')}: {d[i]:g} puts the blade "
            f"{100 * (rel[i] - 1):+.0f} % from the set's median (more than "
            f"{100 * OUTLIER:g} %): {_cause(float(rel[i]))}; {ACCEPT}"
        )


def check_weights(blades: BladeSet, limit, disc_unbalance: float, unit: str) -> None:
    """Refuse moment weights that meet the balance limit trivially: every order's
    unbalance is at most ``sum |w - mean(w)| + |disc|``; when that bound is
    :data:`ORDERS_OF_MAGNITUDE` times below the limit, the weights and the limit are most
    likely in different units (kg*m weights against a g*mm limit?).

    Raises
    ------
    ConfigError
        Naming the file, the line of the blade furthest from the mean weight, the column
        and the likely cause.
    """
    if limit is None or blades.moment_weights is None or limit <= 0:
        return
    w = blades.moment_weights
    spread = np.abs(w - w.mean())
    bound = float(spread.sum()) + abs(disc_unbalance)
    if bound * ORDERS_OF_MAGNITUDE < limit:
        i = int(np.argmax(spread))
        raise ConfigError(
            f"{_at(blades, i, 'moment_weight')}: every order meets [sequence] balance_limit "
            f"= {limit:g} {unit} trivially (any order's |U| <= {bound:.3g} {unit}, "
            f"more than {ORDERS_OF_MAGNITUDE:g} times below): the weights and the limit are "
            f"likely in different units (kg*m weights against a g*mm limit?); {ACCEPT}"
        )
