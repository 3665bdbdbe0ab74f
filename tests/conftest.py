import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

import patopt  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def lumped(n=26, kc=0.05, kind="mass", eta=0.003):
    return patopt.LumpedDisc(
        n_blades=n,
        blade_mass=1.0,
        disc_mass=1.0,
        blade_stiffness=1.0,
        disc_stiffness=1.0,
        coupling_stiffness=kc,
        loss_factor=eta,
        mistuning=kind,
    )


def three_dof_sector(n=7, kind="mass"):
    """A CyclicModel with a two-DOF blade and a consistent (non-diagonal) blade mass.

    Sector DOFs: (blade tip, blade mid, disc). Exercises the general Cholesky path.
    """
    m0 = np.array([[0.5, 0.1, 0.0], [0.1, 0.8, 0.0], [0.0, 0.0, 2.0]])
    k_blade = np.array([[1.0, -1.0, 0.0], [-1.0, 3.0, -2.0], [0.0, -2.0, 2.0]])
    kc = 0.08
    k0 = k_blade + np.diag([0.0, 0.0, 1.5 + 2 * kc])
    k1 = np.zeros((3, 3))
    k1[2, 2] = -kc
    mb = np.zeros((3, 3))
    mb[:2, :2] = m0[:2, :2]
    return patopt.CyclicModel(
        n_blades=n,
        sector_mass=m0,
        sector_stiffness=k0,
        sector_coupling=k1,
        blade_dofs=[0, 1],
        force_dofs=[0],
        response_dofs=[0, 1],
        loss_factor=0.004,
        mistuning=kind,
        blade_mass_matrix=mb,
        blade_stiffness_matrix=k_blade,
    )


def family(n=26, kind="mass"):
    nd = np.arange(n // 2 + 1)
    freqs = 100.0 * (1.0 + 0.08 * (1 - np.exp(-nd / 3.0)))
    return patopt.FamilyModel(
        n_blades=n, tuned_frequencies=freqs, loss_factor=0.003, mistuning=kind
    )


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def shipped_config_text(name: str) -> str:
    """A shipped config's text with its ``[model] file`` made absolute (to copy it elsewhere)."""
    text = (ROOT / "configs" / name).read_text()
    return text.replace('file = "models/', f'file = "{(ROOT / "configs").as_posix()}/models/')


#: A 7-blade lumped disc at 2EO: the head of the small configs of the robust-design tests.


def lumped_toml(n: int, engine_orders=(3,), loss_factor: float = 0.01) -> str:
    """The ``[model]`` (a unit lumped disc, coupling 0.05) and ``[excitation]`` tables of a
    test config, as TOML text."""
    return (
        f'[model]\ntype = "lumped"\nn_blades = {n}\nblade_mass = 1.0\ndisc_mass = 1.0\n'
        "blade_stiffness = 1.0\ndisc_stiffness = 1.0\ncoupling_stiffness = 0.05\n"
        f"loss_factor = {loss_factor}\n[excitation]\n"
        f"engine_orders = [{', '.join(str(e) for e in engine_orders)}]\n"
    )


SMALL_LUMPED = """
[model]
type = "lumped"
n_blades = 7
blade_mass = 1.0
disc_mass = 1.0
blade_stiffness = 1.0
disc_stiffness = 1.0
coupling_stiffness = 0.05
loss_factor = 0.003
[excitation]
engine_orders = [2]
"""


def sequence_case(tmp_path, n: int, spread: float, uncertainty: float, seed: int = 31):
    """Blades ``b.csv`` (deviations within +-spread, moment weights about 1000) and a
    lumped sequencing config ``c.toml`` in ``tmp_path``; returns the deviations."""
    rng = np.random.default_rng(seed)
    dev, w = rng.uniform(-spread, spread, n), rng.normal(1000.0, 20.0, n)
    lines = ["serial,deviation,moment_weight"] + [
        f"S{i:02d},{float(dev[i])!r},{float(w[i])!r}" for i in range(n)
    ]
    (tmp_path / "b.csv").write_text("\n".join(lines) + "\n")
    (tmp_path / "c.toml").write_text(
        lumped_toml(n)
        + f"""
[objective]
kind = "perturbed"
n = 5
[sequence]
balance_limit = 60.0
frequency_uncertainty = {uncertainty}
seed = 6
effort = 0.2
[output]
directory = "out"
"""
    )
    return dev


def run_sequence(tmp_path, name: str) -> dict:
    """``patopt sequence`` on :func:`sequence_case`'s files, in-process: its sequence.json."""
    import json

    from patopt.cli import main

    argv = ["sequence", str(tmp_path / "c.toml"), "--blades", str(tmp_path / "b.csv")]
    assert main([*argv, "--output", str(tmp_path / name)]) == 0
    return json.loads((tmp_path / name / "sequence.json").read_text())


def start_patopt(*args):
    """``python -m patopt ARGS`` as a real process in its own session (for Ctrl-C tests)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [sys.executable, "-m", "patopt", *map(str, args)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def interrupt_after(p, marker, timeout=240):
    """Read stderr until ``marker`` shows, then Ctrl-C; (exit code, all stderr)."""
    seen = []
    while True:
        line = p.stderr.readline()
        if not line:
            break
        seen.append(line)
        if marker in line:
            os.killpg(p.pid, signal.SIGINT)
            break
    _, rest = p.communicate(timeout=timeout)
    return p.returncode, "".join(seen) + rest


def interrupted_line(err):
    """The one ``patopt: interrupted: saved ...`` line of ``err`` (no traceback)."""
    lines = [ln for ln in err.splitlines() if ln.startswith("patopt:")]
    assert "Traceback" not in err, err
    assert len(lines) == 1 and lines[0].startswith("patopt: interrupted: saved"), err
    return lines[0]
