"""Rotating reduced models as config models, under speed sweeps; gradients refused in prepare.

References independent of the reduction: the exact rotating model (fixed speed, and its
own order-tracking pole sum, itself checked against dense solves in test_rotating.py),
the exact model at rest, and the reduced model's own fixed-speed response at one speed.
"""

import dataclasses

import numpy as np
import pytest

import patopt
from patopt.cli import main
from patopt.config import ConfigError, build_model
from patopt.jobs import prepare
from patopt.models.rotating_reduced import RotatingReducedModel
from patopt.models.speed import at_speed
from patopt.models.tracking import RPM, SpeedSweep


@pytest.fixture(autouse=True, scope="module")
def _one_blas_thread():
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


SPIN = {"spin_softening": True, "blade_geometric_stiffness": 6.0}


def rel(a, b):
    return float(np.abs(np.asarray(a) / np.asarray(b) - 1).max())


@pytest.mark.parametrize("mistuning", ["mass", "stiffness"])
def test_reduced_sweep_on_every_family_is_the_exact_sweep(mistuning):
    """All four families span the disc: the projected K_e, K_g - K_s, M, G and blade blocks
    give the exact order-tracking response (peaks and peak speeds)."""
    model = patopt.CoriolisDisc(n_blades=12, gamma=0.062, mistuning=mistuning, **SPIN)
    d = np.random.default_rng(31).uniform(-0.05, 0.05, (4, 12))
    rng = (180.0, 280.0)
    exact = patopt.forced_response(SpeedSweep(model, rng), d, [2, -5])
    red = RotatingReducedModel.from_cyclic(model, [0, 1, 2, 3])
    full = patopt.forced_response(SpeedSweep(red, rng), d, [2, -5])
    assert rel(full.blade_peaks, exact.blade_peaks) < 1e-9
    assert rel(full.blade_peak_frequency, exact.blade_peak_frequency) < 1e-9
    assert rel(full.tuned_peak, exact.tuned_peak) < 1e-9


def test_reduced_zero_width_sweep_is_its_fixed_speed_response():
    """One speed W: the sweep's projected K(W) = K_e + W^2 (K_g - K_s) is the fixed-speed
    reduced model's K at W, with the basis built at W (omega_rotation = W)."""
    source = patopt.CoriolisDisc(gamma=0.031, **SPIN)
    d = np.random.default_rng(6).uniform(-0.05, 0.05, (3, 24))
    for w, e in ((231.0, 2), (120.0, -3)):
        red = RotatingReducedModel(source=source, families=[0, 1], omega_rotation=w)
        assert red.omega_rotation == w
        res = patopt.forced_response(SpeedSweep(red, (w, w)), d, [e])
        tuned = patopt.frequency_response(red, np.zeros(24), e, [abs(e) * w]).max()
        assert res.tuned_peak[0] == pytest.approx(tuned, rel=1e-9)
        for b in range(3):
            x = patopt.frequency_response(red, d[b], e, [abs(e) * w])[0]
            assert np.allclose(res.blade_peaks[b, :, 0] * tuned, x, rtol=1e-9, atol=0)


def untuned_cases():
    """Cases not used to choose the families or the method: another gamma and engine
    orders (one aliased backward, -7), another blade count with stiffness mistuning."""
    return [
        (patopt.CoriolisDisc(gamma=0.031, **SPIN), [3, -7], (150.0, 195.0)),
        (patopt.CoriolisDisc(n_blades=16, gamma=0.062, mistuning="stiffness", **SPIN), [3, 6],
         (180.0, 235.0)),
    ]  # fmt: skip


@pytest.mark.parametrize("case", [0, 1])
def test_reduced_accuracy_on_untuned_cases_fixed_and_sweep(case):
    """Three families against the exact rotating model, at the fixed speed and under the
    sweep: within 0.5 % (measured up to 0.22 % over 32 patterns,
    studies/rotating_reduced_accuracy.py);
    one family is several % off, so the test can tell the two apart."""
    exact, eos, rng = untuned_cases()[case]
    d = np.random.default_rng(case + 40).uniform(-0.05, 0.05, (6, exact.n_blades))
    want_fixed = patopt.forced_response(exact, d, eos).amplification
    want_sweep = patopt.forced_response(SpeedSweep(exact, rng), d, eos).amplification
    errors = {}
    for fams in ([0], [0, 1, 2]):
        red = RotatingReducedModel.from_cyclic(exact, fams)
        fixed = patopt.forced_response(red, d, eos).amplification
        sweep = patopt.forced_response(SpeedSweep(red, rng), d, eos).amplification
        errors[len(fams)] = (rel(fixed, want_fixed), rel(sweep, want_sweep))
    assert max(errors[3]) < 5e-3, errors
    assert max(errors[1]) > 1e-2, errors


def test_reduced_at_rest_is_the_reduction_of_the_resting_disc():
    """replace(omega_rotation=0) (the with/without-Coriolis comparisons): the reduction of
    the disc at rest (K_e, no Coriolis); with every family the exact resting response."""
    source = patopt.CoriolisDisc(n_blades=12, gamma=0.062, **SPIN)
    red = RotatingReducedModel.from_cyclic(source, [0, 1, 2, 3])
    still = dataclasses.replace(red, omega_rotation=0.0)
    assert not still.rotating and still.families == (0, 1, 2, 3)
    d = np.random.default_rng(2).uniform(-0.05, 0.05, (4, 12))
    exact = patopt.forced_response(at_speed(source, 0.0), d, [2, 5])
    got = patopt.forced_response(still, d, [2, 5])
    assert rel(got.blade_peaks, exact.blade_peaks) < 1e-9
    spin = patopt.forced_response(red, d, [2, 5])
    assert rel(spin.blade_peaks, exact.blade_peaks) > 1e-3  # rotation matters here


def test_from_cyclic_of_the_resting_reductions_keeps_coriolis_on_a_rotating_model():
    """FamilyModel.from_cyclic and ReducedModel.from_cyclic return the rotating reduction;
    ReducedModel's residual there is the static force residual: with every family it is
    the exact model, and on an untuned case (gamma, engine orders) its default (the
    targeted family and the next, with residual) is within 1 % of the exact rotating model
    at the fixed speed and under the sweep (measured 0.22 %), a single family with the
    residual closer than without it."""
    exact, eos, rng = untuned_cases()[0]
    fam = patopt.FamilyModel.from_cyclic(exact)
    assert isinstance(fam, RotatingReducedModel) and fam.families == (0,)
    d = np.random.default_rng(77).uniform(-0.05, 0.05, (6, 24))
    one = patopt.forced_response(RotatingReducedModel.from_cyclic(exact, [0]), d, eos)
    assert np.array_equal(patopt.forced_response(fam, d, eos).blade_peaks, one.blade_peaks)
    red = patopt.ReducedModel.from_cyclic(exact)
    assert red.families == (0, 1) and red.residual
    want = patopt.forced_response(exact, d, eos).amplification
    want_sweep = patopt.forced_response(SpeedSweep(exact, rng), d, eos).amplification
    assert rel(patopt.forced_response(red, d, eos).amplification, want) < 1e-2
    assert rel(patopt.forced_response(SpeedSweep(red, rng), d, eos).amplification,
               want_sweep) < 1e-2  # fmt: skip
    with_res = RotatingReducedModel(source=exact, families=[0], residual=True)
    err = rel(patopt.forced_response(with_res, d, eos).amplification, want)
    assert err < 0.5 * rel(one.amplification, want)
    small = patopt.CoriolisDisc(n_blades=12, gamma=0.062, **SPIN)
    full = patopt.ReducedModel.from_cyclic(small, families=[0, 1, 2, 3])
    d12 = d[:, :12]
    assert rel(patopt.forced_response(full, d12, [2, 5]).blade_peaks,
               patopt.forced_response(small, d12, [2, 5]).blade_peaks) < 1e-9  # fmt: skip
    with pytest.raises(ValueError, match="band: not with a rotating model"):
        patopt.ReducedModel.from_cyclic(exact, band=(100.0, 900.0))
    with pytest.raises(ValueError, match="residual must be true or false"):
        RotatingReducedModel(source=exact, residual="yes")


SOURCE = """[model]
type = "coriolis"
n_blades = 12
gamma = 0.062
spin_softening = true
blade_geometric_stiffness = 6.0
"""


def reduced_toml(out, sweep=True, families="[0, 1]"):
    ex = 'sweep = "speed"\nspeed_range = [1900.0, 2600.0]\nspeed_unit = "rpm"\n' if sweep else ""
    return (
        f'[model]\ntype = "rotating_reduced"\nsource = "source.toml"\nfamilies = {families}\n'
        f'[excitation]\nengine_orders = [2, 5]\n{ex}[output]\ndirectory = "{out}"\n'
    )


def test_config_type_matches_the_python_model_and_refuses_bad_input(tmp_path, capsys):
    import json

    (tmp_path / "source.toml").write_text(SOURCE)
    cfg = tmp_path / "red.toml"
    cfg.write_text(reduced_toml(tmp_path / "out"))
    d = np.random.default_rng(4).uniform(-0.05, 0.05, 12)
    np.savetxt(tmp_path / "d.csv", d[None, :], delimiter=",")
    argv = ["evaluate", str(cfg), "--deviations", str(tmp_path / "d.csv"), "--json",
            str(tmp_path / "e.json")]  # fmt: skip
    assert main(argv) == 0
    got = json.loads((tmp_path / "e.json").read_text())["patterns"][0]["amplification"]
    source = patopt.CoriolisDisc(n_blades=12, gamma=0.062, **SPIN)
    sweep = SpeedSweep(RotatingReducedModel.from_cyclic(source, [0, 1]),
                       (1900.0 * RPM, 2600.0 * RPM))  # fmt: skip
    want = patopt.forced_response(sweep, d, [2, 5]).amplification
    assert [got["2"], got["5"]] == pytest.approx(want.tolist(), rel=1e-12)
    capsys.readouterr()
    for table, match in (
        ({"families": [1, 2]}, r"\[model\] families: .*family 0"),
        ({"families": [0, 9]}, r"\[model\] families: must be in 0..3"),
        ({"families": "all"}, r"\[model\] families: must be"),
        ({"source": {"type": "lumped", "n_blades": 6, "blade_mass": 1.0, "disc_mass": 1.0,
                     "blade_stiffness": 1.0, "disc_stiffness": 1.0, "coupling_stiffness": 0.05,
                     "loss_factor": 0.003}}, r"\[model\] source: .*sector_gyroscopic"),
        ({"omega_rotation": -1.0}, r"\[model\] omega_rotation"),
        ({"band": [1.0, 2.0]}, r"\[model\] band: unknown key"),
    ):  # fmt: skip
        section = {"type": "rotating_reduced", "source": "source.toml", **table}
        with pytest.raises(ConfigError, match=match):
            build_model(section, tmp_path)
    cfg.write_text(reduced_toml(tmp_path / "out", families="[3]"))
    assert main(["evaluate", str(cfg)]) == 2
    assert "[model] families" in capsys.readouterr().err


@pytest.mark.parametrize("sweep", [False, True])
def test_commands_run_on_the_rotating_reduced_model(tmp_path, sweep):
    """evaluate, study, run, campbell and (under the sweep) sequence and mc with and
    without Coriolis take it."""
    (tmp_path / "source.toml").write_text(SOURCE)
    base = reduced_toml(tmp_path / "out", sweep)
    dev = np.random.default_rng(3).uniform(-0.03, 0.03, 12)
    blades = ["serial,deviation"] + [f"B{j},{v:.5f}" for j, v in enumerate(dev)]
    (tmp_path / "blades.csv").write_text("\n".join(blades) + "\n")
    extra = {
        "evaluate": ("", {}),
        "mc": ("[mc]\nranges = [0.05]\nn_samples = 10\nseed = 4\ncoriolis = \"both\"\n"
               "[compute]\nworkers = 1\n", {}),
        "study": ("[study]\nn = 4\nrange = 0.005\nseed = 3\nworst_case = false\n"
                  '[[study.patterns]]\nname = "h"\nfamily = "harmonic"\nharmonic = 2\n'
                  "amplitude = 0.05\n", {}),
        "run": ('[pattern]\nfamily = "harmonic"\n[pattern.search]\nharmonic = [1, 3]\n'
                'amplitude = [0.01, 0.1]\n[objective]\nkind = "nominal"\n[search]\n'
                "n_trials = 2\nseed = 1\n", {}),
        "sequence": ('[objective]\nkind = "nominal"\n[sequence]\nseed = 1\neffort = 0.02\n',
                     {"blades": str(tmp_path / "blades.csv")}),
    }  # fmt: skip
    if not sweep:  # mc and sequence cost a dozen seconds each: once (under the sweep)
        del extra["mc"], extra["sequence"]
    done = {}
    for cmd, (text, opts) in extra.items():
        job = prepare(cmd, base + text, base_dir=tmp_path, options=opts)
        done[cmd] = job.execute(tmp_path / cmd, progress=lambda f, m: None)
    assert not sweep or (tmp_path / "mc" / "coriolis_comparison.csv").exists()
    h = 0.05 * np.sin(2 * np.pi * 2 * np.arange(12) / 12)  # families.Harmonic
    model = build_model({"type": "rotating_reduced", "source": "source.toml",
                         "families": [0, 1]}, tmp_path)  # fmt: skip
    if sweep:
        model = SpeedSweep(model, (1900.0 * RPM, 2600.0 * RPM))
    nominal = float(patopt.forced_response(model, h, 2).amplification)
    assert done["study"]["patterns"][0]["2EO nominal"] == pytest.approx(nominal, rel=1e-9)
    if sweep:
        assert sorted(done["sequence"]["order"]) == sorted(f"B{j}" for j in range(12))
    # campbell: the exact source's diagram (the reduction approximates only the response)
    camp = prepare("campbell", base, base_dir=tmp_path, options={"n_speeds": 5})
    got = camp.execute(tmp_path / "camp", progress=lambda f, m: None)["crossings"]
    exact_cfg = SOURCE + base[base.index("[excitation]") :]
    want = prepare("campbell", exact_cfg, base_dir=tmp_path, options={"n_speeds": 5})
    assert got == want.execute(tmp_path / "camp2", progress=lambda f, m: None)["crossings"]
    assert (tmp_path / "camp" / "campbell.csv").read_text() == (
        tmp_path / "camp2" / "campbell.csv"
    ).read_text()


# -- gradients refused in prepare ------------------------------------------------------
#: Every command x setting that needs AF gradients: (command, TOML added, options, the
#: field the error names).
NEEDS_GRADIENTS = [
    ("sensitivity", "", {"deviations": "d.csv"}, "command"),
    ("study", '[study]\nn = 4\nrange = 0.005\n[[study.patterns]]\nname = "h"\n'
     'family = "harmonic"\nharmonic = 2\namplitude = 0.05\n', {}, "[study] worst_case"),
    ("run", '[pattern]\nfamily = "harmonic"\n[pattern.search]\nharmonic = [1, 3]\n'
     'amplitude = [0.01, 0.1]\n[objective]\nkind = "worst_case"\nn = 4\nstarts = 1\n'
     "[search]\nn_trials = 2\n", {}, "[objective] kind"),
    ("run", '[pattern]\nfamily = "harmonic"\n[pattern.search]\nharmonic = [1, 3]\n'
     'amplitude = [0.01, 0.1]\n[objective]\nkind = "composite"\ncomponents = [{kind = '
     '"nominal"}, {kind = "worst_case", n = 4, starts = 1}]\n[search]\nn_trials = 2\n', {},
     "[objective] components[1] kind"),
    ("run", '[pattern]\nfamily = "free"\nstart = { family = "harmonic", harmonic = 2, '
     'amplitude = 0.05 }\n[objective]\nkind = "nominal"\n', {}, "[pattern] family"),
    ("pareto", '[objective]\nkind = "worst_case"\nn = 4\nstarts = 1\n[pareto]\npop_size = 4\n'
     "n_generations = 1\n", {}, "[objective] kind"),
    ("tolerance", "", {"deviations": "d.csv", "target": 2.0}, "tolerance of a pattern"),
]  # fmt: skip


@pytest.mark.parametrize("model", ["exact sweep", "reduced", "reduced sweep"])
@pytest.mark.parametrize("case", range(len(NEEDS_GRADIENTS)))
def test_gradients_are_refused_in_prepare(tmp_path, model, case):
    import time

    command, text, options, field = NEEDS_GRADIENTS[case]
    (tmp_path / "source.toml").write_text(SOURCE)
    np.savetxt(tmp_path / "d.csv", np.zeros((1, 12)), delimiter=",")
    if model == "exact sweep":
        base = SOURCE + (
            '[excitation]\nengine_orders = [2]\nsweep = "speed"\nspeed_range = [200.0, 260.0]\n'
            f'[output]\ndirectory = "{tmp_path / "out"}"\n'
        )
    else:
        base = reduced_toml(tmp_path / "out", sweep=model == "reduced sweep")
    start = time.perf_counter()
    with pytest.raises(ConfigError, match="needs AF gradients") as info:
        prepare(command, base + text, base_dir=tmp_path, options=options)
    assert str(info.value).startswith(field + ":"), str(info.value)
    assert ("sweep" if "sweep" in model else "rotating_reduced") in str(info.value)
    assert time.perf_counter() - start < 10.0  # refused before computing
    assert not (tmp_path / "out").exists()


def test_gradient_refusal_exits_2_from_the_cli_and_fixed_speed_still_runs(tmp_path, capsys):
    (tmp_path / "source.toml").write_text(SOURCE)
    np.savetxt(tmp_path / "d.csv", np.zeros((1, 12)), delimiter=",")
    cfg = tmp_path / "red.toml"
    cfg.write_text(reduced_toml(tmp_path / "out"))
    assert main(["sensitivity", str(cfg), "--deviations", str(tmp_path / "d.csv")]) == 2
    err = capsys.readouterr().err
    assert "needs AF gradients" in err and 'sweep = "speed"' in err
    # the exact model at one speed keeps its gradients: the same study is not refused
    exact = SOURCE + (
        "[excitation]\nengine_orders = [2]\n"
        f'[output]\ndirectory = "{tmp_path / "out"}"\n' + NEEDS_GRADIENTS[1][1]
    )
    assert prepare("study", exact, base_dir=tmp_path) is not None


@pytest.mark.parametrize("residual", [False, True])
def test_conformance_kit_passes_on_the_rotating_reduced_model(residual):
    """patopt.testing.check_model: the pole sum against the dense solve of the reduced
    system, tuned AF 1, blade rotation, aliasing, batching (reversal: not a symmetry)."""
    from patopt.testing import check_model

    source = patopt.CoriolisDisc(n_blades=12, gamma=0.062, **SPIN)
    model = RotatingReducedModel(source=source, families=[0, 1], residual=residual)
    out = check_model(model, engine_orders=(2, 5))
    assert out.pop("reversal").startswith("not a symmetry")
    assert set(out.values()) == {"passed"}, out
