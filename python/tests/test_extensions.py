"""The keys beyond the study through `simulate`: excitation and activation
dynamics, profiles (numbers, lists, numpy arrays, gradients), work columns,
numpy values, and errors that name the Python argument."""

import csv
import os
import pathlib
import subprocess

import numpy as np
import pytest

import massmuscle

from conftest import cli_binary


def test_step_excitation_gives_an_activation_in_0_1_rising_from_0():
    r = massmuscle.simulate(excitation="step", excitation_max=0.6, excitation_on=0.002, t_end=0.05)
    T = r.t.size
    assert r.excitation.shape == (T,) and r.activation.shape == (T,)
    assert np.all((r.activation >= 0) & (r.activation <= 1))
    assert r.activation[0] == 0.0
    before = r.t < 0.002
    assert before.any() and np.all(r.activation[before] == 0) and np.all(r.excitation[before] == 0)
    assert np.all(r.excitation[r.t > 0.002] == 0.6)
    assert np.all(np.diff(r.activation) >= -1e-12), "a(t) rises towards u_max while u is on"
    assert 0.5 < r.activation[-1] < 0.6
    # Without dynamics there is nothing to report.
    c = massmuscle.simulate(t_end=0.01)
    assert c.excitation is None and c.activation is None


def test_excitation_and_activation_agree_with_the_cli(tmp_path):
    kw = dict(excitation="bursts", burst_frequency=100.0, duty=0.3, activation_time=0.01, t_end=0.03, masses=6)
    r = massmuscle.simulate(**kw)
    flags = []
    for k, v in kw.items():
        flags += ["--" + k.replace("_", "-"), str(v)]
    out = subprocess.run([cli_binary(), "simulate", *flags, "--out", str(tmp_path)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    with open(tmp_path / "timeseries.csv") as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    assert len(rows) == r.t.size
    for name, ours in [("time_s", r.t), ("excitation", r.excitation), ("activation", r.activation),
                       ("work_active_j", r.work[:, 0]), ("work_passive_j", r.work[:, 1]),
                       ("work_load_j", r.work[:, 2])]:
        theirs = np.array([float(row[name]) for row in rows])
        assert np.allclose(ours, theirs, rtol=1e-12, atol=0), name


@pytest.mark.parametrize("key,n", [("activation_weights", 4), ("area_profile", 4), ("mass_profile", 5)])
def test_a_profile_as_list_numpy_array_or_gradient_gives_the_same_result(key, n):
    # 1 -> 0.25 in equal steps: exact in binary, however it is computed.
    values = [1.0 - 0.75 * i / (n - 1) for i in range(n)]
    forms = [values, np.array(values), np.linspace(1.0, 0.25, n), {"from": 1.0, "to": 0.25},
             {"from": np.float64(1.0), "to": np.float64(0.25)}]
    results = [massmuscle.simulate(**{key: form}, masses=5, activation=0.5, t_end=0.01) for form in forms]
    uniform = massmuscle.simulate(masses=5, activation=0.5, t_end=0.01)
    for r in results[1:]:
        assert r.max_strain_rate == results[0].max_strain_rate
        assert np.array_equal(r.x, results[0].x) and np.array_equal(r.segment_force, results[0].segment_force)
    assert not np.array_equal(results[0].x, uniform.x), "the profile has an effect"
    # A number is the same everywhere.
    same = massmuscle.simulate(**{key: np.float64(1.0)}, masses=5, activation=0.5, t_end=0.01)
    assert np.array_equal(same.x, uniform.x)


def test_numpy_scalars_work_like_python_numbers():
    a = massmuscle.simulate(activation=0.3, masses=6, load=0.02, t_end=0.01, energy=True)
    b = massmuscle.simulate(activation=np.float64(0.3), masses=np.int64(6), load=np.float64(0.02),
                            t_end=np.array(0.01), energy=np.bool_(True))
    assert np.array_equal(a.x, b.x) and a.max_strain_rate == b.max_strain_rate
    c = massmuscle.simulate(activation=0.3, masses=6.0, load=0.02, t_end=0.01)  # an integral float
    assert np.array_equal(a.x, c.x)


def test_work_has_four_columns_that_sum_to_the_kinetic_energy():
    r = massmuscle.simulate(activation=0.2, masses=8, damping=0.05, t_end=0.01)
    assert r.work.shape == (r.t.size, 4) and massmuscle.WORK_COLUMNS == ("active", "passive", "load", "damping")
    assert np.all(r.work[0] == 0)
    active, passive, load, damping = r.work.T
    assert active[-1] > 0 and load[-1] < 0 and damping[-1] < 0 and np.all(damping <= 0)
    assert r.kinetic_energy[-1] == pytest.approx(r.work[-1].sum(), rel=1e-6)


def test_segment_force_at_rest_is_f0_times_q_fa_fv_plus_fp():
    r = massmuscle.simulate(activation=0.2, masses=4, t_end=0.001)
    f0 = r.summary["muscle"]["max_isometric_force_n"]
    assert np.allclose(r.segment_force[0], f0 * (0.2 + massmuscle.curves.Fp(0.0)), rtol=1e-12)
    weighted = massmuscle.simulate(activation=0.2, masses=4, t_end=0.001, activation_weights=[1.0, 0.5, 0.0])
    assert np.allclose(weighted.segment_force[0], f0 * (0.2 * np.array([1.0, 0.5, 0.0]) + massmuscle.curves.Fp(0.0)))


@pytest.mark.parametrize("kw,arg,fragment", [
    (dict(t_end=-1.0), "t_end", "-1"),
    (dict(strain_limit=0.5), "strain_limit", "-1 < strain_limit < 0"),
    (dict(max_steps=0), "max_steps", "0"),
    (dict(excitation="step", excitation_max=2.0), "excitation_max", "0 <= excitation_max <= 1"),
    (dict(excitation_on=0.1), "excitation_on", "only with excitation"),
    (dict(eccentric_gain=0.7), "eccentric_gain", "eccentric_plateau - eccentric_gain = 1"),
    (dict(activation_weights=[1.0, 0.5]), "activation_weights", "15 values"),
    (dict(mass_profile={"from": 1.0, "to": 0.0}), "mass_profile", "0 (element 16 of 16)"),
    (dict(excitation="bursts"), "burst_frequency", "(missing)"),
    (dict(scale=2.0, mass=1.0), "mass", "not both"),
])
def test_a_bad_value_raises_value_error_naming_the_python_argument(kw, arg, fragment):
    with pytest.raises(ValueError) as e:
        massmuscle.simulate(**kw)
    msg = str(e.value)
    assert msg.startswith(f"invalid value for `{arg}`: "), msg
    assert fragment in msg, msg
    assert not any(k["name"] in msg for k in massmuscle.keys() if "-" in k["name"]), msg


def test_an_unknown_keyword_is_a_type_error_with_suggestions():
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'activaton' \(did you mean activation"):
        massmuscle.simulate(activaton=0.5)
    with pytest.raises(TypeError, match=r"'t_ned' \(did you mean t_end\?\)"):
        massmuscle.simulate(t_ned=0.5)
    with pytest.raises(TypeError, match=r"'exitation_max' \(did you mean excitation_max"):
        massmuscle.simulate(exitation_max=0.5)
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'zzz'$"):
        massmuscle.simulate(zzz=1)


@pytest.mark.parametrize("kw,arg", [
    (dict(activation="high"), "activation"),
    (dict(fibre=1), "fibre"),
    (dict(energy="yes"), "energy"),
    (dict(activation_weights="flat"), "activation_weights"),
    (dict(t_end=object()), "t_end"),
])
def test_a_value_of_the_wrong_type_is_a_type_error_naming_the_argument(kw, arg):
    with pytest.raises(TypeError, match=f"argument '{arg}' must be"):
        massmuscle.simulate(**kw)


def test_an_excitation_table_from_a_path(tmp_path):
    table = tmp_path / "u.csv"
    table.write_text("time_s,excitation\n0,0\n0.005,1\n")
    r = massmuscle.simulate(excitation="table", excitation_file=table, t_end=0.01, masses=4)
    assert np.allclose(r.excitation, np.clip(r.t / 0.005, 0, 1), atol=1e-12)
    assert r.activation[-1] > 0.1


def test_sweep_takes_numpy_values_and_the_new_keys():
    table = massmuscle.sweep({"activation": np.array([0.2, 0.5]), "excitation": "step",
                              "activation_time": np.float64(0.01), "t_end": 0.01, "masses": np.int64(4)})
    assert list(table["activation"]) == [0.2, 0.5]
    for k, a in enumerate([0.2, 0.5]):
        r = massmuscle.simulate(activation=a, excitation="step", activation_time=0.01, t_end=0.01, masses=4,
                                record=False)
        assert table["max_strain_rate"][k] == r.max_strain_rate
