"""The Python layer's rough edges (issue 23 items 3 and 7-14) and the lists
Python reads from the library instead of copying them (issue 20 item 7).
Each test failed on the code before the fix (docs/python.md says what the
package now promises)."""

import csv
import errno
import inspect
import json
import os
import pathlib
import shutil
import subprocess
import sys
import textwrap
import threading
import types
import typing
import warnings

import numpy as np
import pytest

import massmuscle
from massmuscle import _core

from conftest import ROOT, cli_binary

QUIET = dict(masses=4, t_end=0.01)


def quiet(**kw):
    """simulate without the warning of a run stopped by t_end."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", massmuscle.MassmuscleWarning)
        return massmuscle.simulate(**kw)


def strain_table(folder: pathlib.Path, name: str = "strain.csv") -> pathlib.Path:
    path = folder / name
    path.write_text("time_s,strain\n0,0\n0.005,0.01\n0.01,0\n")
    return path


# ---- item 3: no built library in git

def test_no_built_extension_is_tracked_and_a_build_is_ignored():
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    tracked = subprocess.run(["git", "ls-files", "python/massmuscle"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout.split()
    assert tracked and not [f for f in tracked if f.endswith((".so", ".pyd", ".dylib"))], tracked
    ignored = subprocess.run(["git", "check-ignore", "-q", "python/massmuscle/_core.abi3.so"], cwd=ROOT)
    assert ignored.returncode == 0, "a build of the extension into python/massmuscle/ is not ignored"


# ---- item 7: one exception class per mistake, Python's words

def missing_file_calls(tmp_path):
    nope = str(tmp_path / "nope.csv")
    return [
        ("strain_file", nope, lambda: massmuscle.simulate(protocol="strain-table", strain_file=nope, masses=4)),
        ("excitation_file", nope, lambda: massmuscle.simulate(excitation="table", excitation_file=nope, **QUIET)),
        ("config", nope, lambda: massmuscle.simulate(config=nope)),
        ("strain_file", nope, lambda: massmuscle.sweep(
            {"protocol": "strain-table", "strain_file": nope, "masses": [4, 5]})),
        ("excitation_file", nope, lambda: massmuscle.force_velocity_curve(
            loads=[0.2, 0.4], excitation="table", excitation_file=nope, masses=4)),
        ("spec", str(tmp_path / "nope.toml"), lambda: massmuscle.sweep(str(tmp_path / "nope.toml"))),
        ("dirs", nope, lambda: massmuscle.merge(nope)),
    ]


def test_a_folder_given_for_a_file_is_is_a_directory_error(tmp_path):
    with pytest.raises(IsADirectoryError) as e:
        massmuscle.simulate(protocol="strain-table", strain_file=str(tmp_path), masses=4)
    assert e.value.filename == str(tmp_path) and "strain_file" in str(e.value), e.value
    with pytest.raises(IsADirectoryError):
        massmuscle.simulate(config=tmp_path)


@pytest.mark.parametrize("case", range(7))
def test_a_missing_file_is_file_not_found_everywhere(tmp_path, case):
    name, path, call = missing_file_calls(tmp_path)[case]
    with pytest.raises(FileNotFoundError) as e:
        call()
    assert e.value.errno == errno.ENOENT and e.value.filename == path, e.value
    if name != "spec":
        assert name in str(e.value) and "os error" not in str(e.value), str(e.value)


def test_an_unknown_key_is_the_same_class_in_simulate_and_in_a_sweep(tmp_path):
    with pytest.raises(massmuscle.UnknownKeyError) as a:
        massmuscle.simulate(activaton=0.2)
    with pytest.raises(massmuscle.UnknownKeyError) as b:
        massmuscle.sweep({"activaton": [0.2, 0.3]})
    with pytest.raises(massmuscle.UnknownKeyError):
        massmuscle.sweep("activaton = [0.2, 0.3]\n")
    with pytest.raises(massmuscle.UnknownKeyError) as c:
        massmuscle.force_velocity_curve(loads=[0.2, 0.4], activaton=0.2)
    assert str(c.value).startswith("force_velocity_curve() got an unexpected keyword argument 'activaton'")
    for e in (a.value, b.value, c.value):
        assert isinstance(e, TypeError) and isinstance(e, ValueError)
        assert "did you mean activation?" in str(e), str(e)
        assert "massmuscle keys`" not in str(e), "a CLI command in a Python message"


def test_failure_messages_use_python_names_and_segment_is_none_when_no_segment_failed():
    with pytest.raises(massmuscle.SimulationError) as e:
        massmuscle.simulate(max_steps=5, masses=4)
    text = str(e.value)
    assert "max_steps" in text and "max-steps" not in text, text
    assert text.count(" t = ") == 1, text
    assert e.value.segment is None, "a step limit is not a segment's failure"


def test_folder_messages_use_python_arguments(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    r = quiet(**QUIET)
    with pytest.raises(ValueError) as e:
        r.save(tmp_path)
    assert "force=True" in str(e.value) and "--force" not in str(e.value), str(e.value)
    with pytest.raises(ValueError, match="`dirs`") as e:
        massmuscle.merge(tmp_path)
    assert "DIR" not in str(e.value)
    with pytest.raises(FileNotFoundError):
        massmuscle.merge(tmp_path / "nowhere")


def test_a_folder_locked_by_another_thread_says_so(tmp_path):
    out = tmp_path / "run"
    started, second_done = threading.Event(), threading.Event()
    errors = []

    def hold(done, total):
        started.set()
        second_done.wait(60)
        raise RuntimeError("stop the first sweep")

    def first():
        try:
            massmuscle.sweep({"activation": [round(0.1 + 0.001 * k, 3) for k in range(400)], **QUIET},
                             out=out, jobs=1, callback=hold)
        except RuntimeError:
            pass

    t = threading.Thread(target=first)
    t.start()
    try:
        assert started.wait(60)
        try:
            massmuscle.sweep({"activation": [0.5], **QUIET}, out=out, jobs=1)
        except ValueError as e:
            errors.append(str(e))
    finally:
        second_done.set()
        t.join(60)
    assert errors, "the second sweep into a locked folder ran"
    assert "this same Python process" in errors[0] and "another thread" in errors[0], errors[0]
    assert "--out" not in errors[0], errors[0]


# ---- item 8: arguments validated and named

@pytest.mark.parametrize("call,exc,name", [
    (lambda: massmuscle.simulate(masses=2**70), ValueError, "masses"),
    (lambda: massmuscle.simulate(record="yes", **QUIET), TypeError, "record"),
    (lambda: massmuscle.simulate(strict=1, **QUIET), TypeError, "strict"),
    (lambda: massmuscle.sweep({"masses": [4, 5], "t_end": 0.01}, jobs="2"), TypeError, "jobs"),
    (lambda: massmuscle.sweep({"masses": [4, 5], "t_end": 0.01}, force="no"), TypeError, "force"),
    (lambda: massmuscle.sweep({"masses": [4, 2**70]}), ValueError, "masses"),
    (lambda: massmuscle.force_velocity_curve(loads=[0.2, 0.4], jobs=2.0, masses=4), TypeError, "jobs"),
    (lambda: massmuscle.study("never-written", masses=2.7), TypeError, "masses"),
    (lambda: massmuscle.study("never-written", masses="16"), TypeError, "masses"),
    (lambda: massmuscle.study("never-written", masses=True), TypeError, "masses"),
    (lambda: massmuscle.study("never-written", jobs="2"), TypeError, "jobs"),
])
def test_bad_arguments_are_refused_naming_them(call, exc, name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(exc) as e:
        call()
    assert name in str(e.value), str(e.value)
    assert not (tmp_path / "never-written").exists()


# ---- item 9: Python names in tables, one map to the CLI's files

def test_sweep_tables_use_python_names_and_the_csv_keeps_toml_names(tmp_path):
    spec = {"burst_frequency": [2.0, 3.0], "excitation": "bursts", "masses": 4, "t_end": 0.05}
    table = massmuscle.sweep(spec, out=tmp_path / "s")
    assert "burst_frequency" in table and "t_end" in table, table.columns
    assert not [c for c in table.columns if "-" in c], table.columns
    assert list(table["burst_frequency"]) == [2.0, 3.0]
    lines = [l for l in (tmp_path / "s" / "sweep.csv").read_text().splitlines() if not l.startswith("#")]
    header = lines[0].split(",")
    assert "burst-frequency" in header and "burst_frequency" not in header, header


def test_the_series_table_of_the_docs_is_generated_from_the_library():
    sys.path.insert(0, str(ROOT / "scripts"))
    import importlib.machinery
    import importlib.util

    loader = importlib.machinery.SourceFileLoader("gen_python_keys", str(ROOT / "scripts" / "gen-python-keys"))
    spec = importlib.util.spec_from_loader("gen_python_keys", loader)
    g = importlib.util.module_from_spec(spec)
    loader.exec_module(g)
    docs = ROOT / "docs" / "python.md"
    assert docs.read_text(encoding="utf-8") == g.generated(docs, _core.keys(), _core.series()), \
        "docs/python.md is stale: run scripts/gen-python-keys"


def csv_table(path):
    rows = [l for l in path.read_text().splitlines() if not l.startswith("#")]
    header = rows[0].split(",")
    data = np.array([[float(x) for x in l.split(",")] for l in rows[1:]])
    return {name: data[:, j] for j, name in enumerate(header)}


def expand(pattern, count):
    return [pattern.format(p=k + 1, n=k + 1) for k in range(count)] if "{" in pattern else [pattern]


def test_every_series_is_where_the_docs_say_in_the_files_the_cli_writes(tmp_path):
    # A model with every optional series: damping, activation dynamics and a tendon.
    r = quiet(masses=5, protocol="isometric", tendon_slack=1.0, excitation="step", excitation_max=1.0,
              damping=0.05, t_end=0.02)
    r.save(tmp_path / "run")
    files = {name: csv_table(tmp_path / "run" / name) for name in ("timeseries.csv", "segments.csv")}
    for info in _core.series():
        array = getattr(r, info["name"])
        assert array is not None, info["name"]
        file, _, columns = info["csv"].partition(" ")
        columns = [c.strip() for c in columns.split(",")]
        width = 1 if array.ndim == 1 else array.shape[1]
        names = [n for c in columns for n in expand(c, width)]
        assert len(names) == width, (info["name"], names)
        for j, name in enumerate(names):
            assert name in files[file], f"{info['name']}: no column {name} in {file}"
            column = array if array.ndim == 1 else array[:, j]
            np.testing.assert_allclose(files[file][name], column, rtol=1e-11, atol=1e-300,
                                       err_msg=f"{info['name']} -> {file} {name}")


# ---- item 10: paths

def test_a_spec_path_with_an_equals_sign_is_a_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "q=0.2").mkdir()
    (tmp_path / "q=0.2" / "spec.toml").write_text("masses = [4, 5]\nt-end = 0.01\n")
    assert len(massmuscle.sweep("q=0.2/spec.toml")) == 2
    with pytest.raises(FileNotFoundError):
        massmuscle.sweep("q=0.3/spec.toml")
    assert len(massmuscle.sweep("masses = [4, 5]\nt-end = 0.01\n")) == 2


def test_a_config_file_takes_its_paths_from_its_folder_and_arguments_override_it(tmp_path, monkeypatch):
    folder = tmp_path / "runs"
    folder.mkdir()
    table = strain_table(folder)
    (folder / "run.toml").write_text('protocol = "strain-table"\nstrain-file = "strain.csv"\nmasses = 4\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    r = quiet(config=str(folder / "run.toml"), t_end=0.008)
    direct = quiet(protocol="strain-table", strain_file=str(table), masses=4, t_end=0.008)
    assert r == direct
    assert r.config["t_end"] == 0.008, "the argument overrides the file"


def test_result_config_holds_absolute_paths_and_reproduces_from_anywhere(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    strain_table(tmp_path)
    r = quiet(protocol="strain-table", strain_file="strain.csv", masses=4)
    assert os.path.isabs(r.config["strain_file"]), r.config["strain_file"]
    monkeypatch.chdir(tmp_path.parent)
    assert quiet(**r.config) == r


def test_save_writes_the_clis_run_folder_and_load_reads_it_back(tmp_path):
    r = quiet(masses=4, protocol="sinusoid", frequency=20.0, cycles=2)
    r.save(tmp_path / "py")
    written = sorted(p.name for p in (tmp_path / "py").iterdir())
    assert {"summary.json", "config.toml", "timeseries.csv", "segments.csv"} <= set(written), written
    again = massmuscle.load(tmp_path / "py")
    assert again == r
    # An edited summary is not what its config runs.
    summary = json.loads((tmp_path / "py" / "summary.json").read_text())
    summary["work_j"] = 1.0
    (tmp_path / "py" / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(ValueError, match="work_j"):
        massmuscle.load(tmp_path / "py")
    with pytest.raises(FileNotFoundError):
        massmuscle.load(tmp_path / "nowhere")
    # The same folder as the CLI's (the summary's wall time aside).
    binary = cli_binary()
    subprocess.run([binary, "simulate", "--config", str(tmp_path / "py" / "config.toml"),
                    "--out", str(tmp_path / "cli")], check=True, capture_output=True)
    assert sorted(p.name for p in (tmp_path / "cli").iterdir()) == written
    for name in ("timeseries.csv", "segments.csv", "config.toml"):
        assert (tmp_path / "cli" / name).read_text() == (tmp_path / "py" / name).read_text(), name


# ---- item 11: results tell what they are

def test_reprs_show_the_protocols_headline_metrics():
    iso = quiet(protocol="isometric", t_end=0.05, excitation="step", masses=4)
    assert "peak_end_force_n=" in repr(iso) and "force_rise_time_50_s=" in repr(iso), repr(iso)
    loop = quiet(protocol="sinusoid", frequency=20.0, cycles=2, masses=4)
    assert f"work_per_cycle_j[-1]={loop.metrics['work_per_cycle_j'][-1]:.6g}" in repr(loop), repr(loop)
    assert len(repr(quiet(masses=4))) < 200


def test_to_xarray_carries_the_metrics_and_units():
    pytest.importorskip("xarray")
    r = quiet(protocol="sinusoid", frequency=20.0, cycles=2, masses=4)
    ds = r.to_xarray()
    for name, value in r.metrics.items():
        if value is None:
            continue
        assert name in ds.attrs, name
        np.testing.assert_array_equal(np.asarray(ds.attrs[name]), np.asarray(value))
        assert ds.attrs["units"][name] == massmuscle.METRIC_UNITS[name]
    assert ds.attrs["units"]["work_per_cycle_j"] == "J" and ds.attrs["status"] == "ok"


def test_record_false_results_refuse_frames_with_a_hint():
    r = quiet(record=False, **QUIET)
    for method in ("to_dataframe", "to_xarray"):
        with pytest.raises(ValueError, match="record=True"):
            getattr(r, method)()


def test_tables_have_units_an_html_repr_and_keep_the_fit():
    table = massmuscle.sweep({"t_end": [0.01, 0.02], "masses": 4})
    units = table.attrs["units"]
    assert (units["t_end"], units["mass_kg"], units["max_strain_rate"], units["status"]) == ("s", "kg", "1/s", "")
    assert set(units) == set(table.columns)
    html = table._repr_html_()
    assert html.startswith("<table>") and "max_strain_rate" in html and "1/s" in html
    pd = pytest.importorskip("pandas")
    df = table.to_dataframe()
    assert isinstance(df, pd.DataFrame) and df.attrs["units"] == units
    fv = massmuscle.force_velocity_curve(loads=[0.1, 0.3, 0.5], masses=4)
    assert fv.fit is not None and fv.to_dataframe().attrs["fit"] == fv.fit
    assert fv.attrs["units"]["peak_strain_rate"] == "1/s"


# ---- item 12: the stubs catch typos

def run_mypy(tmp_path, code=None, package=False):
    pytest.importorskip("mypy", reason="mypy is in python/requirements-test.txt")
    if package:
        target = ["-p", "massmuscle"]
    else:
        path = tmp_path / "snippet.py"
        path.write_text(textwrap.dedent(code))
        target = [str(path)]
    env = dict(os.environ, MYPY_CACHE_DIR=str(tmp_path / ".mypy_cache"))
    return subprocess.run([sys.executable, "-m", "mypy", "--strict", "--no-error-summary", *target],
                          cwd=tmp_path, capture_output=True, text=True, env=env, timeout=600)


def test_mypy_strict_refuses_a_misspelt_key_and_accepts_correct_use(tmp_path):
    bad = run_mypy(tmp_path, """
        import massmuscle
        massmuscle.simulate(activaton=0.2)
    """)
    assert bad.returncode == 1 and "activaton" in bad.stdout, bad.stdout + bad.stderr
    good = run_mypy(tmp_path, """
        from typing import Dict, Optional
        import massmuscle
        r = massmuscle.simulate(activation=0.2, masses=4, t_end=0.01)
        df = r.to_dataframe()
        ds = r.to_xarray()
        t = massmuscle.sweep({"activation": [0.2, 0.3]}, jobs=1)
        frame = t.to_dataframe()
        units: Dict[str, str] = t.attrs["units"]
        rate: Optional[float] = r.max_strain_rate
        again: massmuscle.Result = massmuscle.load("run")
    """)
    assert good.returncode == 0, good.stdout + good.stderr


def test_the_package_itself_passes_mypy_strict(tmp_path):
    checked = run_mypy(tmp_path, package=True)
    assert checked.returncode == 0, checked.stdout + checked.stderr


def public_callables():
    for name in massmuscle.__all__:
        obj = getattr(massmuscle, name)
        if inspect.isfunction(obj):
            yield name, obj
        elif inspect.isclass(obj) and obj.__module__ == "massmuscle":
            for attr, member in vars(obj).items():
                if inspect.isfunction(member) and (not attr.startswith("_") or attr == "__init__"):
                    yield f"{name}.{attr}", member
    for name in ("Fa", "Fv", "Fp"):
        yield f"curves.{name}", getattr(massmuscle.curves, name)


def test_every_public_function_and_method_is_annotated():
    missing = []
    for name, f in public_callables():
        sig = inspect.signature(f)
        if sig.return_annotation is inspect.Signature.empty and not name.endswith("__init__"):
            missing.append(f"{name} -> ?")
        for p in sig.parameters.values():
            if p.name != "self" and p.annotation is inspect.Parameter.empty:
                missing.append(f"{name}({p.name})")
    assert not missing, missing


# ---- item 13: the progress bar after Ctrl-C

class FakeBar:
    made = []

    def __init__(self, **kw):
        self.closed = 0
        self.total = self.n = None
        FakeBar.made.append(self)

    def refresh(self):
        pass

    def close(self):
        self.closed += 1


@pytest.fixture
def fake_tqdm(monkeypatch):
    FakeBar.made = []
    module = types.ModuleType("tqdm.auto")
    module.tqdm = FakeBar
    monkeypatch.setitem(sys.modules, "tqdm", types.ModuleType("tqdm"))
    monkeypatch.setitem(sys.modules, "tqdm.auto", module)
    return FakeBar


#: A sweep long enough to be interrupted half-way (hundreds of points).
LONG = {"activation": [round(0.1 + 0.002 * k, 3) for k in range(400)], "masses": 16, "t_end": 0.05}


def interrupt(done, total):
    """Ctrl-C at the first report, long before the end."""
    assert done < total
    raise KeyboardInterrupt


def test_ctrl_c_closes_the_bar_once(fake_tqdm):
    with pytest.raises(KeyboardInterrupt):
        massmuscle.sweep(LONG, jobs=1, progress=True, callback=interrupt)
    assert [b.closed for b in fake_tqdm.made] == [1], "the interrupted bar is left open"
    massmuscle.sweep({"masses": [4, 5, 6], "t_end": 0.01}, jobs=1, progress=True)
    assert [b.closed for b in fake_tqdm.made] == [1, 1]
    assert fake_tqdm.made[1].n == fake_tqdm.made[1].total == 3


def test_the_plain_line_is_ended_once_after_ctrl_c_and_after_the_end(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "tqdm.auto", None)  # no tqdm: the plain line
    with pytest.raises(KeyboardInterrupt):
        massmuscle.sweep(LONG, jobs=1, progress=True, callback=interrupt)
    err = capsys.readouterr().err
    assert err.endswith("\n") and err.count("\n") == 1, repr(err)
    massmuscle.sweep({"masses": [4, 5, 6], "t_end": 0.01}, jobs=1, progress=True)
    err = capsys.readouterr().err
    assert err.count("sweep: 3/3 points") == 1 and err.endswith("3/3 points\n"), repr(err)


# ---- item 14: rise times from the onset

def test_rise_times_from_the_onset_do_not_move_with_the_onset():
    at_zero = quiet(protocol="isometric", excitation="step", excitation_on=0.0, masses=4, t_end=0.15)
    later = quiet(protocol="isometric", excitation="step", excitation_on=0.05, masses=4, t_end=0.2)
    for level in ("50", "90"):
        since_start = later.metrics[f"force_rise_time_{level}_s"]
        from_onset = later.metrics[f"force_rise_time_{level}_from_onset_s"]
        assert from_onset == pytest.approx(since_start - 0.05, abs=1e-15)
        # The muscle rests until the onset: the same rise, 0.05 s later.
        assert from_onset == pytest.approx(at_zero.metrics[f"force_rise_time_{level}_s"], rel=1e-4)
        assert at_zero.metrics[f"force_rise_time_{level}_from_onset_s"] == at_zero.metrics[
            f"force_rise_time_{level}_s"]
    assert massmuscle.METRIC_UNITS["force_rise_time_50_from_onset_s"] == "s"


# ---- issue 20 item 7: the lists come from the library

PROTOCOL_RUNS = {
    "isotonic": dict(masses=4),
    "prestretch": dict(protocol="prestretch", prestretch=0.05, masses=4),
    "isometric": dict(protocol="isometric", t_end=0.02, masses=4),
    "sinusoid": dict(protocol="sinusoid", frequency=20.0, cycles=2, masses=4),
    "ramp": dict(protocol="ramp", ramp_rate=-0.5, t_end=0.02, masses=4),
}


@pytest.mark.parametrize("protocol", PROTOCOL_RUNS)
def test_the_lists_python_reads_match_what_a_run_returns(protocol):
    raw = dict(_core.simulate(PROTOCOL_RUNS[protocol]))
    summary = json.loads(raw.pop("summary"))
    for extra in ("config", "excitation_onset", "requested"):
        raw.pop(extra, None)
    series = {s["name"]: s for s in _core.series()}
    assert set(raw) == set(series), "series returned by the core and listed by it differ"
    fields = {f.name for f in massmuscle.Result.__dataclass_fields__.values()}
    assert set(series) <= fields, set(series) - fields
    metrics = {m["name"]: m for m in _core.metrics()}
    # Every metric the summary reports has its unit, and the table units agree.
    kinds = {"shortening"} if protocol in ("isotonic", "prestretch") else {
        "energetics", {"sinusoid": "work_loop", "isometric": "isometric"}.get(protocol, "length_control")}
    reported = {m for m in metrics if metrics[m]["kind"] in kinds}
    assert reported <= set(summary), reported - set(summary)
    for name, unit in summary["units"].items():
        if name in massmuscle.METRIC_UNITS:
            assert massmuscle.METRIC_UNITS[name] == unit, name
    assert summary["status"] in dict(_core.statuses())


def test_every_metric_has_a_unit():
    missing = [m["name"] for m in _core.metrics() if not m["unit"]]
    assert not missing, f"metrics without a table column or a unit in crates/massmuscle-py/src/lists.rs: {missing}"
    per_cycle = {m["name"] for m in _core.metrics() if m["per_cycle"]}
    assert "work_per_cycle_j" in per_cycle and "t_peak_end_force" not in per_cycle


def test_pythons_tables_are_the_cores():
    assert massmuscle.UNITS == {s["name"]: s["unit"] for s in _core.series()}
    assert massmuscle._STATUS_MESSAGES == dict(_core.statuses())
    assert set(massmuscle._METRIC_FIELDS) == {m["name"] for m in _core.metrics() if m["kind"] != "shortening"}
    assert {"ok", "peak_not_interior", "no_shortening", "unreachable", "failed"} == set(massmuscle._STATUS_MESSAGES)
