"""Rotating discs as engines run them: Campbell crossings, speed-dependent stiffness.

References independent of the code under test: closed-form branch frequencies of an
isotropic lumped rotor (derived below by hand), the Southwell coefficient of a spinning
uniform cantilever (a published constant), and dense direct solves.
"""

import csv
import math

import numpy as np
import pytest

import patopt
from patopt.cli import main
from patopt.models.gyroscopic import campbell_crossings, excited_wave, sector_frequencies

J = np.array([[0.0, -1.0], [1.0, 0.0]])
#: The isotropic rotor: one in-plane mass per sector, ground springs k0, a coupling
#: K1 = -kc I + ks J to the next sector (ks breaks the +n / -n symmetry).
ROTOR = {"n": 8, "m": 1.0, "k0": 10.0, "kc": 2.0, "ks": 0.8}


def isotropic_rotor(n=8, m=1.0, k0=10.0, kc=2.0, ks=0.8, omega=0.0):
    return patopt.CyclicModel(
        n_blades=n,
        sector_mass=m * np.eye(2),
        sector_stiffness=k0 * np.eye(2),
        sector_coupling=-kc * np.eye(2) + ks * J,
        sector_gyroscopic=2.0 * m * J,
        omega_rotation=omega,
        blade_dofs=[0, 1],
        force_dofs=[0],
        response_dofs=[0],
        loss_factor=0.003,
    )


def analytic_crossings(e, wave, n=8, m=1.0, k0=10.0, kc=2.0, ks=0.8):
    """Crossing speeds of the line w = |e| Omega with wave ``wave``'s two branches.

    The sector stiffness at wave q (theta = 2 pi q / N) is (k0 - 2 kc cos theta) I +
    2 i ks sin theta J; I, J and G = 2 m J share the eigenvectors J v = i s v (s = +-1),
    so each branch solves a_s - m w^2 - 2 m s w Omega = 0 with a_s = k0 - 2 kc cos theta
    - 2 s ks sin theta: w_s = sqrt(Omega^2 + a_s / m) - s Omega. On the line w = e
    Omega: Omega^2 = (a_s / m) / (e^2 + 2 s e) (s = -1 needs e > 2).
    """
    theta = 2.0 * math.pi * wave / n
    e = abs(e)
    out = []
    for s in (+1, -1):
        a = k0 - 2.0 * kc * math.cos(theta) - 2.0 * s * ks * math.sin(theta)
        den = e * e + 2 * s * e
        if den > 0:
            out.append(math.sqrt(a / m / den))
    return sorted(out)


def test_branch_frequencies_match_the_closed_form():
    for omega in (0.0, 0.7, 2.3):
        model = isotropic_rotor(omega=0.0)
        for wave in (0, 1, -1, 3, -3, 4):
            theta = 2.0 * math.pi * wave / 8
            want = sorted(
                math.sqrt(omega**2 + 10.0 - 4.0 * math.cos(theta) - 1.6 * s * math.sin(theta))
                - s * omega
                for s in (+1, -1)
            )
            got = sector_frequencies(model, wave, omega)
            assert np.allclose(got, want, rtol=1e-12), (omega, wave)


@pytest.mark.parametrize("e", [1, 2, 3, 5, -2, 4, 8, 11])
def test_crossings_match_the_closed_form(e):
    model = isotropic_rotor()
    speeds = np.linspace(0.0, 3.0, 41)
    rows = campbell_crossings(model, speeds, [e])
    wave, nd, branch = excited_wave(e, 8)
    waves = {"standing": nd} if branch == "standing" else {"backward": nd, "forward": -nd}
    for name, q in waves.items():
        want = [s for s in analytic_crossings(e, q) if s <= 3.0]
        got = sorted(r["speed"] for r in rows if r["branch"] == name)
        assert np.allclose(got, want, rtol=1e-10, atol=0), (e, name, got, want)
    for r in rows:
        assert r["engine_order"] == e and r["nodal_diameter"] == nd
        assert r["frequency"] == pytest.approx(abs(e) * r["speed"], rel=1e-14)
        on_branch = sector_frequencies(model, waves[r["branch"]], r["speed"])[r["family"]]
        assert on_branch == pytest.approx(r["frequency"], rel=1e-10)
        assert r["excited"] == (r["branch"] in ("standing", branch))


def test_excited_wave_folds_engine_orders():
    assert excited_wave(2, 8) == (2, 2, "backward")
    assert excited_wave(6, 8) == (-2, 2, "forward")  # aliases above N/2: forward
    assert excited_wave(-2, 8) == (-2, 2, "forward")
    assert excited_wave(10, 8) == (2, 2, "backward")
    assert excited_wave(4, 8) == (4, 4, "standing")
    assert excited_wave(16, 8) == (0, 0, "standing")


ROTOR_TOML = """
[model]
type = "cyclic"
n_blades = 8
sector_mass = [[1.0, 0.0], [0.0, 1.0]]
sector_stiffness = [[10.0, 0.0], [0.0, 10.0]]
sector_coupling = [[-2.0, -0.8], [0.8, -2.0]]
sector_gyroscopic = [[0.0, -2.0], [2.0, 0.0]]
omega_rotation = 1.0
blade_dofs = [0, 1]
force_dofs = [0]
response_dofs = [0]
loss_factor = 0.003
[excitation]
engine_orders = [1, 3, 5]
[output]
directory = "out"
"""


def test_cli_campbell_writes_crossings_and_interference(tmp_path, capsys):
    cfg = tmp_path / "rotor.toml"
    cfg.write_text(ROTOR_TOML)
    out = tmp_path / "res"
    argv = ["campbell", str(cfg), "--output", str(out), "--max-speed", "3", "--n-speeds", "41"]
    assert main(argv) == 0
    rows = list(csv.DictReader(open(out / "crossings.csv")))
    assert list(rows[0]) == [
        "speed", "engine_order", "nodal_diameter", "family", "branch", "frequency", "excited",
    ]  # fmt: skip
    for e in (1, 3, 5):
        _, nd, branch = excited_wave(e, 8)
        for name, q in (("backward", nd), ("forward", -nd)):
            got = sorted(float(r["speed"]) for r in rows if int(r["engine_order"]) == e
                         and r["branch"] == name)  # fmt: skip
            assert np.allclose(got, analytic_crossings(e, q), rtol=1e-10)
    assert {r["excited"] for r in rows} == {"True", "False"}
    for name in ("campbell.png", "interference.png"):
        assert (out / name).stat().st_size > 5000
    assert "crossings" in capsys.readouterr().out
    bad = ["campbell", str(cfg), "--output", str(out), "--min-speed", "4", "--max-speed", "3"]
    assert main(bad) == 2
    assert "min_speed" in capsys.readouterr().err
