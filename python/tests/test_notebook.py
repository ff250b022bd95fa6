"""The package as a researcher in a notebook uses it (issue 11): exceptions
that pickle and name the argument, numpy values and typed tables, result
objects like solve_ivp's that round-trip through their config, Ctrl-C
within a fraction of a second (a real SIGINT to a child process), progress
and a clean namespace."""

import json
import pickle
import signal
import subprocess
import sys
import textwrap
import time
import warnings

import numpy as np
import pytest

import massmuscle

QUIET = dict(masses=4, t_end=0.01)


def quiet(**kw):
    """simulate without the warning of a run stopped by t_end."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", massmuscle.MassmuscleWarning)
        return massmuscle.simulate(**kw)


# ---- (5) exceptions

def failure():
    with pytest.raises(massmuscle.SimulationError) as e:
        massmuscle.simulate(scale=25, load=0.0, t_end=2.0, record=False)
    return e.value


def test_simulation_error_lives_in_the_package_and_pickles():
    e = failure()
    assert type(e).__module__ == "massmuscle" and "SimulationError" in massmuscle.__all__
    again = pickle.loads(pickle.dumps(e))
    assert type(again) is massmuscle.SimulationError
    assert (again.t, again.segment, str(again)) == (e.t, e.segment, str(e))
    assert "0-based" in massmuscle.SimulationError.__doc__


def test_simulation_error_segment_is_0_based_and_the_message_says_the_time_once():
    e = failure()
    r = quiet(scale=25, load=0.0, t_end=0.11)  # just before the collapse
    assert e.segment == int(np.argmin(r.segment_strain[-1])) == r.segment_strain.shape[1] - 1
    assert str(e).count(" t = ") == 1, str(e)


@pytest.mark.parametrize("kw,exc,fragment", [
    (dict(max_steps=-1), ValueError, "invalid value for `max_steps`: -1"),
    (dict(activation="0.5"), TypeError, "argument 'activation' must be float, not str"),
    (dict(masses=2.5), ValueError, "invalid value for `masses`: 2.5"),
    (dict(t_eval=[0.0, 0.2, 0.1], **QUIET), ValueError, "invalid value for `t_eval`"),
    (dict(t_eval=[[0.1]], **QUIET), ValueError, "invalid value for `t_eval`"),
    (dict(t_eval="soon", **QUIET), TypeError, "argument 't_eval'"),
])
def test_bad_arguments_name_the_python_argument(kw, exc, fragment):
    with pytest.raises(exc) as e:
        massmuscle.simulate(**kw)
    assert fragment in str(e.value), str(e.value)


def test_the_curves_refuse_none_and_half_a_custom_fibre():
    with pytest.raises(TypeError, match="strain"):
        massmuscle.curves.Fa(None)
    with pytest.raises(ValueError, match="curvature"):
        massmuscle.curves.Fv(-1.0, epsdot0=-5.0)
    with pytest.raises(ValueError, match="epsdot0"):
        massmuscle.curves.Fv(-1.0, curvature=0.2)
    assert massmuscle.curves.Fv(-5.0, epsdot0=-5.0, curvature=0.18) == pytest.approx(0.0, abs=1e-15)


# ---- (4) parity

def test_sweep_takes_numpy_ints_keeps_int_columns_and_the_fixed_keys():
    table = massmuscle.sweep({"masses": np.arange(4, 6), "t_end": 0.01, "fibre": "slow"}, jobs=-1)
    assert len(table) == 2
    assert table["masses"].dtype == np.int64 and list(table["masses"]) == [4, 5]
    assert list(table["t_end"]) == [0.01, 0.01] and table["t_end"].dtype == np.float64
    assert list(table["fibre"]) == ["slow", "slow"]
    r = quiet(masses=5, t_end=0.01, fibre="slow", record=False)
    assert table["max_strain_rate"][1] == r.max_strain_rate
    assert "Table(2 rows" in repr(table)


@pytest.mark.parametrize("jobs", [0, -2, 2**70])
def test_bad_jobs_is_a_value_error_naming_it(jobs):
    with pytest.raises((ValueError, OverflowError)) as e:
        massmuscle.sweep({"masses": [4]}, jobs=jobs)
    assert "jobs" in str(e.value) or isinstance(e.value, OverflowError)
    if jobs != 2**70:
        assert "-1" in str(e.value)


def test_another_specs_folder_says_force_true(tmp_path):
    massmuscle.sweep({"masses": [4], "t_end": 0.01}, out=tmp_path)
    with pytest.raises(ValueError) as e:
        massmuscle.sweep({"masses": [5], "t_end": 0.01}, out=tmp_path)
    assert "force=True" in str(e.value) and "--force" not in str(e.value)
    assert len(massmuscle.sweep({"masses": [5], "t_end": 0.01}, out=tmp_path, force=True)) == 1


def test_file_problems_are_os_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        massmuscle.sweep("nonexistent.toml")
    with pytest.raises(FileNotFoundError):
        massmuscle.sweep(tmp_path / "missing.toml")
    a_file = tmp_path / "file"
    a_file.write_text("x")
    for out in [a_file, a_file / "below"]:
        with pytest.raises(NotADirectoryError) as e:
            massmuscle.sweep({"masses": [4]}, out=out)
        assert str(out) in str(e.value)
    with pytest.raises(NotADirectoryError):
        massmuscle.study(a_file)


def test_a_spec_file_works_as_str_and_path(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text("masses = [4, 5]\nt-end = 0.01\n")
    assert massmuscle.sweep(str(spec)) == massmuscle.sweep(spec)


# ---- (3) result objects

def test_a_result_is_short_to_print_and_says_success_and_message():
    r = massmuscle.simulate(masses=4)
    assert r.success and r.status == "ok" and r.message == "the run ended normally"
    assert len(repr(r)) < 200 and repr(r).startswith("Result(status='ok'"), repr(r)


def test_a_status_other_than_ok_warns_or_with_strict_raises():
    early = dict(masses=4, t_end=0.0005)  # before the peak
    with pytest.warns(massmuscle.MassmuscleWarning, match="peak_not_interior"):
        r = massmuscle.simulate(**early)
    assert not r.success and "no interior peak" in r.message
    with pytest.raises(massmuscle.SimulationError, match="peak_not_interior"):
        massmuscle.simulate(strict=True, **early)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        massmuscle.simulate(masses=4, strict=True)  # ok: neither


@pytest.mark.parametrize("kw", [
    dict(masses=6, activation=0.3),
    dict(scale=3, excitation="bursts", burst_frequency=30, duty=0.4, t_end=0.05,
         fast_fraction={"from": 0, "to": 1}, area_profile=np.linspace(1.2, 0.8, 15), damping=0.05),
    dict(protocol="prestretch", activation=0.6, masses=5),
    dict(protocol="sinusoid", frequency=20.0, cycles=1, masses=5),
])
def test_config_round_trips_bit_for_bit(kw):
    r = quiet(**kw)
    again = quiet(**r.config)
    assert again == r
    assert again.config == r.config
    assert np.array_equal(again.x, r.x) and again.solver["steps"] == r.solver["steps"]


def test_equality_works_and_sees_differences():
    a, b, c = quiet(masses=4), quiet(masses=4), quiet(masses=5)
    assert a == a and a == b and a != c and (a == 1) is False


def test_muscle_parameters_are_attributes():
    r = quiet(masses=4, scale=2.0)
    assert r.muscle.masses == 4 and r.muscle.scale == 2.0
    assert r.muscle.mass_kg == pytest.approx(1.045e-3 * 8, rel=1e-3)
    assert r.muscle.max_isometric_force_n == r.summary["muscle"]["max_isometric_force_n"]


def test_t_eval_samples_the_dense_output_at_the_requested_times():
    t_eval = np.linspace(0.0, 0.01, 11)
    r = quiet(t_eval=t_eval, **QUIET)
    plain = quiet(**QUIET)
    assert np.array_equal(r.t, plain.t) and np.array_equal(r.x, plain.x)  # step rows unchanged
    d = r.dense
    assert np.array_equal(d.t, t_eval)
    assert d.x.shape == (11, 4) and d.work.shape == (11, 4) and d.segment_strain.shape == (11, 3)
    assert np.array_equal(d.x[0], plain.x[0]) and np.array_equal(d.x[-1], plain.x[-1])
    # Between the steps: the solution, as a run that ends exactly there has it.
    for k in [2, 5, 8]:
        end = quiet(masses=4, t_end=t_eval[k])
        assert np.allclose(d.x[k], end.x[-1], rtol=1e-6, atol=1e-9 * 0.034), k
        assert np.allclose(d.v[k], end.v[-1], rtol=1e-4, atol=1e-6 * 0.34), k
    assert d.kinetic_energy[5] == pytest.approx(d.work[5].sum(), rel=1e-5)
    # Times after the run's end are left out.
    short = massmuscle.simulate(masses=4, t_eval=[0.0, 0.0005, 5.0])
    assert list(short.dense.t) == [0.0, 0.0005]


def test_to_dataframe_and_to_xarray_have_named_dimensions_and_units():
    pd = pytest.importorskip("pandas")
    r = quiet(**QUIET)
    df = r.to_dataframe()
    assert isinstance(df, pd.DataFrame) and df.index.name == "time" and len(df) == r.t.size
    assert np.array_equal(df["x_3"].to_numpy(), r.x[:, 3])
    assert np.array_equal(df["work_load"].to_numpy(), r.work[:, 2])
    assert df.attrs["units"]["segment_force_0"] == "N"
    table = massmuscle.sweep({"masses": [4, 5], "t_end": 0.01})
    assert table.to_dataframe().shape[0] == 2


def test_to_xarray():
    pytest.importorskip("xarray")
    r = quiet(**QUIET)
    ds = r.to_xarray()
    assert ds["x"].dims == ("time", "mass") and ds["segment_strain"].dims == ("time", "segment")
    assert ds["work"].dims == ("time", "work_term")
    assert list(ds["work"].coords["work_term"].values) == list(massmuscle.WORK_COLUMNS)
    assert ds["x"].attrs["units"] == "m" and ds["time"].attrs["units"] == "s"
    assert np.array_equal(ds["v"].values, r.v)


# ---- (1) Ctrl-C: a real SIGINT to a child process

def interrupt_child(code, after, tmp_path, ready=None):
    """Runs `code` in a fresh Python, sends SIGINT once it printed
    "started", `after` s passed and `ready()` (if given) holds (polled for
    up to 30 s: a loaded machine is slower); returns (seconds from the
    signal to the exit, stderr)."""
    script = tmp_path / "child.py"
    # A shell's background job inherits SIGINT ignored, and Python then
    # installs no handler: put Python's own back, as a terminal has it.
    prelude = "import signal\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
    script.write_text(prelude + textwrap.dedent(code))
    child = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, cwd=tmp_path)
    assert child.stdout.readline().strip() == "started"
    time.sleep(after)
    deadline = time.monotonic() + 30
    while ready is not None and not ready() and child.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert child.poll() is None, "finished before the signal: make the work longer"
    sent = time.monotonic()
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=30)
    return time.monotonic() - sent, child.returncode, err


def records(journal):
    """The result records of a results.jsonl (not its header line)."""
    return [line for line in journal.read_text().splitlines() if "massmuscle_journal" not in line]


def check_interrupted(lag, rc, err):
    assert "KeyboardInterrupt" in err, err
    assert "PanicException" not in err and "panicked" not in err, err
    assert rc != 0
    print(f"{lag:.3f} s from SIGINT to exit")
    assert lag < 0.5, f"{lag:.3f} s from SIGINT to exit"


def test_ctrl_c_stops_a_simulation_within_a_fraction_of_a_second(tmp_path):
    lag, rc, err = interrupt_child("""
        import massmuscle
        print("started", flush=True)
        massmuscle.simulate(masses=3000, activation=0.2, t_end=50.0, record=False)
    """, 0.5, tmp_path)
    check_interrupted(lag, rc, err)


def test_ctrl_c_right_after_import_raises_keyboard_interrupt_not_a_panic(tmp_path):
    lag, rc, err = interrupt_child("""
        import massmuscle
        print("started", flush=True)
        massmuscle.sweep({"masses": [2000, 2001, 2002], "t_end": 10.0}, jobs=1)
    """, 0.05, tmp_path)
    check_interrupted(lag, rc, err)


def test_ctrl_c_stops_a_sweep_keeps_the_finished_rows_and_a_rerun_resumes(tmp_path):
    spec = {"activation": [round(0.2 + 0.02 * k, 2) for k in range(12)], "masses": 2000}
    code = f"""
        import massmuscle
        print("started", flush=True)
        massmuscle.sweep({spec!r}, out="run", jobs=2)
    """
    path = tmp_path / "run" / "results.jsonl"
    lag, rc, err = interrupt_child(code, 0.5, tmp_path, ready=lambda: path.exists() and len(records(path)) > 0)
    check_interrupted(lag, rc, err)
    journal = records(path)
    assert 0 < len(journal) < 12, len(journal)
    table = massmuscle.sweep(spec, out=tmp_path / "run")
    manifest = json.loads((tmp_path / "run" / "sweep.json").read_text())
    assert manifest["resumed"] == len(journal), "the rerun starts from the finished rows"
    assert len(table) == 12 and list(table["status"]) == ["ok"] * 12


def test_ctrl_c_stops_the_study_and_a_rerun_resumes(tmp_path):
    lag, rc, err = interrupt_child("""
        import massmuscle
        print("started", flush=True)
        massmuscle.study("study-out", jobs=2)
    """, 2.0, tmp_path)
    check_interrupted(lag, rc, err)
    done = len(records(tmp_path / "study-out" / "results.jsonl"))
    assert 0 < done < 900

    def stop_at_once(d, t):
        assert done <= d < 900 and t == 900, "resumes from the journal"
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        massmuscle.study(tmp_path / "study-out", callback=stop_at_once)


# ---- (6) progress

def test_callback_sees_every_point_and_can_stop_the_sweep(tmp_path):
    seen = []
    massmuscle.sweep({"masses": [4, 5, 6], "t_end": 0.01}, jobs=1, callback=lambda d, t: seen.append((d, t)))
    assert seen[-1] == (3, 3) and all(t == 3 for _, t in seen)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)

    class Stop(Exception):
        pass

    def stop(d, t):
        raise Stop

    with pytest.raises(Stop):
        massmuscle.sweep({"masses": [400, 401, 402], "t_end": 1.0}, out=tmp_path, jobs=1, callback=stop)


def test_progress_without_tqdm_prints_a_line(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "tqdm", None)
    monkeypatch.setitem(sys.modules, "tqdm.auto", None)
    massmuscle.sweep({"masses": [4, 5], "t_end": 0.01}, progress=True)
    assert "sweep: 2/2 points" in capsys.readouterr().err


def test_progress_with_tqdm():
    pytest.importorskip("tqdm")
    assert len(massmuscle.sweep({"masses": [4, 5], "t_end": 0.01}, progress=True)) == 2


# ---- (8) the namespace

def test_dir_lists_the_public_names_only():
    names = [n for n in dir(massmuscle) if not n.startswith("__")]
    assert set(names) == set(massmuscle.__all__) - {"__version__"}
    for hidden in ["json", "np", "os", "tempfile", "dataclass", "field"]:
        assert hidden not in dir(massmuscle)
