"""One slot convention in every sequence file: slots 1..N, slot 1 at the reference mark
at the top, clockwise viewed from the front; angles in degrees clockwise from slot 1."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from conftest import lumped_toml

from patopt.cli import main
from patopt.reports import sequence as report

N = 8
CONFIG = (
    lumped_toml(N)
    + """[objective]
kind = "nominal"
[sequence]
balance_limit = 30.0
disc_unbalance = [12.0, 40.0]
seed = 3
effort = 0.1
"""
)


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("slots")
    rng = np.random.default_rng(np.random.SeedSequence(77))
    rows = [f"S{i},{rng.uniform(-0.02, 0.02)!r},{rng.normal(1000, 25)!r}" for i in range(N)]
    # S5 fixed in slot 3 of the file's 1..N numbering
    head = "serial,deviation,moment_weight,fixed_slot"
    rows = [r + (",3" if r.startswith("S5,") else ",") for r in rows]
    (tmp / "b.csv").write_text(head + "\n" + "\n".join(rows) + "\n")
    (tmp / "c.toml").write_text(CONFIG)
    out = tmp / "out"
    assert main(["sequence", str(tmp / "c.toml"), "--blades", str(tmp / "b.csv"),
                 "--output", str(out)]) == 0  # fmt: skip
    return json.loads((out / "sequence.json").read_text()), out


def test_slots_and_the_fixed_slot_count_from_1(result):
    data, out = result
    assert data["slot_convention"] == report.SLOT_CONVENTION
    assert data["slot_convention"]["first"] == 1
    assert data["slot_convention"]["direction"] == "clockwise from front"
    slots = data["slots"]
    assert [s["slot"] for s in slots] == list(range(1, N + 1))
    assert [s["serial"] for s in slots] == data["order"]
    assert data["order"][2] == "S5"  # fixed_slot 3 is the third slot
    assert [s["angle_deg"] for s in slots] == pytest.approx([360 * k / N for k in range(N)])
    rows = list(csv.reader((out / "sequence.csv").read_text().splitlines()[1:]))[1:]
    assert [(int(r[0]), r[1]) for r in rows] == [(s["slot"], s["serial"]) for s in slots]
    md = (out / "sequence.md").read_text()
    assert "clockwise viewed from the front" in md and "| 1 | 0.0 |" in md


def test_the_unbalance_angle_is_in_the_same_frame(result):
    """Independent: the vector sum of each slot's moment weight at its stated angle, plus
    the disc's own unbalance at its angle, is the stated residual unbalance."""
    data, _ = result
    u = sum(
        s["moment_weight"] * complex(np.cos(np.deg2rad(s["angle_deg"])),
                                     np.sin(np.deg2rad(s["angle_deg"])))
        for s in data["slots"]
    )  # fmt: skip
    u += 12.0 * np.exp(1j * np.deg2rad(40.0))
    assert abs(u) == pytest.approx(data["unbalance"], rel=1e-9)
    assert np.rad2deg(np.angle(u)) % 360 == pytest.approx(data["unbalance_angle_deg"] % 360)


def test_the_plot_is_drawn_in_the_convention(result, monkeypatch):
    import matplotlib.pyplot as plt

    data, out = result
    figs = []
    monkeypatch.setattr(plt, "close", lambda fig: figs.append(fig))
    report.plot(out / "again.png", data)
    fig = figs[0]
    disc, vector = fig.axes
    for ax in (disc, vector):
        assert ax.get_theta_direction() == -1  # clockwise
        assert ax.get_theta_offset() == pytest.approx(np.pi / 2)  # zero at the top
    labels = {t.get_text(): t.get_position()[0] for t in disc.texts}
    for k, serial in enumerate(data["order"]):
        assert labels[f"{k + 1}: {serial}"] == pytest.approx(2 * np.pi * k / N)
    legend = [t.get_text() for t in vector.get_legend().get_texts()]
    assert any(
        f"|U| = {data['unbalance']:.3g} g*mm at {data['unbalance_angle_deg']:.1f} deg" in t
        for t in legend
    )
    plt.close(fig)
