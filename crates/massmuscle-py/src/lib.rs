//! Python bindings (`massmuscle._core`). Parsing and conversion only: the
//! physics and the list of keys are the `massmuscle` library's. Every run
//! goes to a worker thread while the calling thread, without the GIL,
//! checks Python's signals every [`POLL`]: Ctrl-C sets the run's cancel
//! flag and raises `KeyboardInterrupt` at once. A panic is turned into
//! `SimulationError` here rather than crossing into Python.

use massmuscle::config::keys::unknown_key;
use massmuscle::config::{key, KeyKind, KeySpec, SimulationConfig, KEYS};
use massmuscle::model::chain::work;
use massmuscle::model::{ActiveForceLength, ForceVelocity, PassiveForceLength};
use massmuscle::output::timeseries;
use massmuscle::protocol::MetricKind;
use massmuscle::protocol::{with_control, RunControl};
use massmuscle::solve::Cancel;
use massmuscle::study::shard::MAX_SHARDS;
use massmuscle::study::{
    merge_shards, run_shard, run_study, run_sweep, PointResult, Shard, ShardWork, SweepOptions,
    SweepSpec,
};
use massmuscle::{ConfigError, Error};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1};
use pyo3::exceptions::{
    PyFileExistsError, PyFileNotFoundError, PyIsADirectoryError, PyNotADirectoryError, PyOSError,
    PyPermissionError, PyRuntimeError, PyTypeError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How often a waiting call checks for Ctrl-C and reports progress.
const POLL: Duration = Duration::from_millis(50);

/// How the key names in an error message are spelt.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Names {
    /// As in TOML and sweep specs (`t-end`).
    Toml,
    /// As Python keyword arguments (`t_end`).
    Python,
}

/// `text` with every key name that has a dash (`t-end`) written as its
/// Python argument (`t_end`); only whole words are replaced.
fn python_names(text: &str) -> String {
    let mut names: Vec<&str> = KEYS
        .iter()
        .map(|k| k.name)
        .filter(|n| n.contains('-'))
        .collect();
    names.sort_by_key(|n| std::cmp::Reverse(n.len()));
    let bytes = text.as_bytes();
    let word = |b: u8| b.is_ascii_alphanumeric() || b == b'_' || b == b'-';
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    'scan: while i < text.len() {
        if i == 0 || !word(bytes[i - 1]) {
            for name in &names {
                let end = i + name.len();
                if text[i..].starts_with(name) && (end == text.len() || !word(bytes[end])) {
                    out.push_str(&name.replace('-', "_"));
                    i = end;
                    continue 'scan;
                }
            }
        }
        let c = text[i..].chars().next().expect("a char at a boundary");
        out.push(c);
        i += c.len_utf8();
    }
    out
}

fn config_error(e: &ConfigError, names: Names) -> PyErr {
    match names {
        Names::Toml => PyValueError::new_err(e.to_string()),
        Names::Python => PyValueError::new_err(python_names(&e.to_string())),
    }
}

/// The library's messages in Python's words: `force=True` for the CLI's
/// `--force`.
fn python_wording(text: &str) -> String {
    text.replace("use --force", "use force=True")
}

/// `massmuscle.SimulationError(message, t, segment)` (defined in Python so
/// that it lives in the package's namespace and pickles); `segment` is
/// 0-based, like the columns of `segment_strain`.
fn simulation_error(
    py: Python<'_>,
    message: &str,
    t: Option<f64>,
    segment: Option<usize>,
) -> PyErr {
    let made = py
        .import("massmuscle._errors")
        .and_then(|m| m.getattr("SimulationError"))
        .and_then(|cls| cls.call1((message, t, segment)));
    match made {
        Ok(value) => PyErr::from_value(value),
        Err(e) => e,
    }
}

/// An I/O error as the `OSError` subclass Python gives for its errno
/// (`FileNotFoundError`, `NotADirectoryError`, ...), naming the file.
fn os_error(path: &str, source: &std::io::Error) -> PyErr {
    use std::io::ErrorKind as K;
    let text = source.to_string();
    let text = text.split(" (os error").next().unwrap_or(&text).to_string();
    if let Some(errno) = source.raw_os_error() {
        // OSError(errno, strerror, filename) picks the subclass itself.
        return PyOSError::new_err((errno, text, path.to_string()));
    }
    let msg = format!("{path}: {text}");
    match source.kind() {
        K::NotFound => PyFileNotFoundError::new_err(msg),
        K::PermissionDenied => PyPermissionError::new_err(msg),
        K::AlreadyExists => PyFileExistsError::new_err(msg),
        K::NotADirectory => PyNotADirectoryError::new_err(msg),
        K::IsADirectory => PyIsADirectoryError::new_err(msg),
        _ => PyOSError::new_err(msg),
    }
}

fn to_py_err(py: Python<'_>, e: Error, names: Names) -> PyErr {
    match e {
        Error::Config(c) => match config_error(&c, names) {
            e if c.allowed.contains("--force") => {
                PyValueError::new_err(python_wording(&e.value(py).to_string()))
            }
            e => e,
        },
        Error::Merge(m) => PyValueError::new_err(m.to_string()),
        Error::Osim(o) => PyValueError::new_err(o.to_string()),
        // The message says the time once, the segment as the user counts
        // them in the arrays.
        Error::Simulation(s) => {
            let at = format!(" at t = {:.9e} s", s.t);
            let message = format!("simulation failed{at}: {}", s.message.replace(&at, ""));
            simulation_error(
                py,
                &message,
                Some(s.t),
                s.segment.map(|n| n.saturating_sub(1)),
            )
        }
        Error::Io { path, source } => os_error(&path, &source),
        other => PyRuntimeError::new_err(python_wording(&other.to_string())),
    }
}

/// Points done and in all, as the runner reports them (for `callback`).
#[derive(Default)]
struct Progress {
    done: AtomicUsize,
    total: AtomicUsize,
}

impl Progress {
    fn set(&self, done: usize, total: usize) {
        self.total.store(total, Ordering::Relaxed);
        self.done.store(done, Ordering::Relaxed);
    }
}

/// Runs `work` on a worker thread under a cancel flag (and `t_eval`),
/// while this thread waits without the GIL and every [`POLL`] checks for
/// Ctrl-C (then cancels the run and raises `KeyboardInterrupt` as soon as
/// the worker has stopped, within a solver step) and calls
/// `callback(done, total)` when the progress changed. An exception raised
/// by the callback cancels the run too.
fn interruptible<T: Send>(
    py: Python<'_>,
    names: Names,
    t_eval: Option<Arc<[f64]>>,
    callback: Option<&Bound<'_, PyAny>>,
    work: impl FnOnce(&Progress) -> Result<T, Error> + Send,
) -> PyResult<T> {
    let cancel = Cancel::new();
    let control = RunControl {
        cancel: Some(cancel.clone()),
        t_eval,
    };
    let progress = Progress::default();
    let finished = AtomicBool::new(false);
    let waiter = std::thread::current();
    let mut reported = (usize::MAX, usize::MAX);
    let mut report = |force: bool| -> PyResult<()> {
        let Some(cb) = callback else { return Ok(()) };
        let now = (
            progress.done.load(Ordering::Relaxed),
            progress.total.load(Ordering::Relaxed),
        );
        if (now != reported || force) && now.1 > 0 {
            reported = now;
            cb.call1(now)?;
        }
        Ok(())
    };
    std::thread::scope(|scope| {
        let worker = scope.spawn(|| {
            let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                with_control(&control, || work(&progress))
            }));
            finished.store(true, Ordering::Release);
            waiter.unpark();
            r
        });
        let mut interrupt: Option<PyErr> = None;
        while !finished.load(Ordering::Acquire) {
            py.detach(|| {
                let start = Instant::now();
                while !finished.load(Ordering::Acquire) && start.elapsed() < POLL {
                    std::thread::park_timeout(POLL.saturating_sub(start.elapsed()));
                }
            });
            if interrupt.is_none() {
                if let Err(e) = py.check_signals().and_then(|_| report(false)) {
                    cancel.cancel();
                    interrupt = Some(e);
                }
            }
        }
        let result = worker.join().and_then(|r| r);
        if let Some(e) = interrupt {
            return Err(e);
        }
        match result {
            Ok(Ok(value)) => {
                report(false)?;
                Ok(value)
            }
            Ok(Err(e)) => Err(to_py_err(py, e, names)),
            Err(_) => Err(simulation_error(
                py,
                "internal error (a panic in the simulator); please report it",
                None,
                None,
            )),
        }
    })
}

/// `jobs` as the runner takes it: None or -1 = one per core.
fn jobs_arg(jobs: Option<i64>) -> PyResult<Option<usize>> {
    match jobs {
        None | Some(-1) => Ok(None),
        Some(n) if n >= 1 => Ok(Some(n as usize)),
        Some(n) => Err(PyValueError::new_err(format!(
            "invalid value for `jobs`: {n} (allowed: an integer >= 1, or -1 or None for one per core)"
        ))),
    }
}

/// The `TypeError` for a keyword that is not a key, with the library's
/// suggestions (as Python arguments).
fn unexpected_keyword(name: &str) -> PyErr {
    let hint = unknown_key(&name.replace('_', "-")).allowed;
    let near = hint
        .split_once("(did you mean ")
        .and_then(|(_, rest)| rest.strip_suffix("?)"))
        .map(|names| format!(" (did you mean {}?)", python_names(names)))
        .unwrap_or_default();
    PyTypeError::new_err(format!(
        "simulate() got an unexpected keyword argument '{name}'{near}"
    ))
}

/// Whether a TOML value has the type of key `spec` (the range is the
/// library's to check).
fn has_kind(spec: &KeySpec, v: &toml::Value) -> bool {
    use toml::Value as V;
    let number = matches!(v, V::Integer(_) | V::Float(_));
    match spec.kind {
        KeyKind::Float | KeyKind::Integer => number,
        KeyKind::Bool => matches!(v, V::Boolean(_)),
        KeyKind::Choice(_) | KeyKind::Path => matches!(v, V::String(_)),
        KeyKind::FloatOrWord(_) => number || matches!(v, V::String(_)),
        KeyKind::Profile => number || matches!(v, V::Array(_) | V::Table(_)),
    }
}

/// The table of keys of a `simulate` call: `None` values are left out;
/// a keyword that is not a key, or a value of the wrong type, is a
/// `TypeError` naming the argument.
fn config_table(config: &Bound<'_, PyDict>) -> PyResult<toml::Table> {
    let mut table = toml::Table::new();
    for (k, v) in config.iter() {
        let name: String = k
            .extract()
            .map_err(|_| PyTypeError::new_err("simulate() keywords must be strings"))?;
        let Some(spec) = key(&name) else {
            return Err(unexpected_keyword(&name));
        };
        if v.is_none() {
            continue;
        }
        let arg = spec.python_name();
        let wrong_type = || -> PyResult<PyErr> {
            Ok(PyTypeError::new_err(format!(
                "simulate() argument '{arg}' must be {}, not {}",
                spec.kind.python_type(),
                v.get_type().name()?
            )))
        };
        let value = match to_toml(&arg, &v) {
            Ok(value) => value,
            Err(e) if e.is_instance_of::<PyTypeError>(v.py()) => return Err(wrong_type()?),
            Err(e) => return Err(e),
        };
        if !has_kind(spec, &value) {
            return Err(wrong_type()?);
        }
        table.insert(spec.name.to_string(), value);
    }
    Ok(table)
}

/// Every simulation key: a list of dicts with `name` (TOML/CLI), `python_name`,
/// `python_type` (an annotation), `unit`, `default`, `range`, `group`, `doc`.
#[pyfunction]
fn keys(py: Python<'_>) -> PyResult<Bound<'_, PyList>> {
    let list = PyList::empty(py);
    for k in KEYS {
        let d = PyDict::new(py);
        d.set_item("name", k.name)?;
        d.set_item("python_name", k.python_name())?;
        d.set_item("python_type", k.kind.python_type())?;
        d.set_item("unit", k.unit)?;
        d.set_item("default", k.default)?;
        d.set_item("range", k.range)?;
        d.set_item("group", k.group)?;
        d.set_item("doc", k.doc)?;
        list.append(d)?;
    }
    Ok(list)
}

/// The whole muscle's apparent force-velocity curve of the muscle in
/// `config` (see `massmuscle.force_velocity_curve`): returns the points as
/// columns and the Hill fit as JSON text.
#[pyfunction]
#[pyo3(signature = (config, loads=None, jobs=None))]
fn force_velocity_curve<'py>(
    py: Python<'py>,
    config: &Bound<'py, PyDict>,
    loads: Option<Vec<f64>>,
    jobs: Option<i64>,
) -> PyResult<Bound<'py, PyDict>> {
    use massmuscle::study::force_velocity::{self as fv, DEFAULT_LOADS};
    let jobs = jobs_arg(jobs)?;
    let table = config_table(config)?;
    let cfg = SimulationConfig::from_table(table).map_err(|e| config_error(&e, Names::Python))?;
    if cfg.load.is_some() {
        let e = ConfigError::new(
            "load",
            "given",
            "not given: the curve sets the load (use loads=)",
        );
        return Err(config_error(&e, Names::Python));
    }
    let plan = cfg.resolve().map_err(|e| config_error(&e, Names::Python))?;
    let q = plan.muscle.activation;
    let loads = loads.unwrap_or_else(|| DEFAULT_LOADS.iter().map(|l| l * q).collect());
    let curve = interruptible(py, Names::Python, None, None, |_| {
        fv::force_velocity_curve(&plan, &loads, jobs)
    })?;
    let out = PyDict::new(py);
    let col =
        |f: &dyn Fn(&fv::CurvePoint) -> f64| -> Vec<f64> { curve.points.iter().map(f).collect() };
    out.set_item("load", PyArray1::from_vec(py, col(&|p| p.load)))?;
    out.set_item(
        "peak_strain_rate",
        PyArray1::from_vec(py, col(&|p| p.peak_strain_rate)),
    )?;
    out.set_item(
        "massless_strain_rate",
        PyArray1::from_vec(py, col(&|p| p.massless_strain_rate)),
    )?;
    out.set_item("ratio", PyArray1::from_vec(py, col(&|p| p.ratio)))?;
    out.set_item(
        "status",
        PyList::new(py, curve.points.iter().map(|p| p.status.as_str()))?,
    )?;
    out.set_item("fit", serde_json::to_string(&curve.fit).expect("JSON"))?;
    Ok(out)
}

/// Runs one simulation of the keys in `config` (Python or TOML names; None
/// values are left out); returns a dict of numpy arrays and the summary
/// JSON text. See `massmuscle.simulate` for the keys and the arrays.
#[pyfunction]
#[pyo3(signature = (config, record=true, t_eval=None))]
fn simulate<'py>(
    py: Python<'py>,
    config: &Bound<'py, PyDict>,
    record: bool,
    t_eval: Option<Vec<f64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let table = config_table(config)?;
    let plan = SimulationConfig::from_table(table)
        .and_then(|c| c.resolve())
        .map_err(|e| config_error(&e, Names::Python))?;
    if let Some(times) = &t_eval {
        RunControl::check_t_eval(times, "t_eval").map_err(|e| config_error(&e, Names::Python))?;
    }
    let t_eval: Option<Arc<[f64]>> = t_eval.map(Arc::from);
    let start = std::time::Instant::now();
    // A failed simulation comes back as a value, so that its partial
    // solution can ride on the exception (`e.partial`).
    let run = interruptible(py, Names::Python, t_eval, None, |_| {
        Ok(massmuscle::simulate(&plan, record))
    })?;
    let outcome = match run {
        Ok(o) => o,
        Err(mut failure) => {
            let partial = failure.partial.take();
            let err = to_py_err(py, Error::Simulation(failure), Names::Python);
            if let Some(traj) = partial.filter(|t| !t.is_empty()) {
                let chain = massmuscle::protocol::length::chain_of(&plan);
                let arrays = series_dict(py, &chain, &traj, plan.muscle.optimal_length)?;
                err.value(py).setattr("partial", arrays)?;
            }
            return Err(err);
        }
    };
    let wall = start.elapsed().as_secs_f64();
    let out = PyDict::new(py);
    let summary = massmuscle::output::summary::summary_json(&outcome, wall);
    out.set_item("summary", serde_json::to_string(&summary).expect("JSON"))?;
    // The resolved settings, every key explicit, as Python arguments.
    let resolved = toml::Value::try_from(plan.to_config())
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
    let config = PyDict::new(py);
    if let toml::Value::Table(t) = resolved {
        for (k, v) in t {
            config.set_item(k.replace('-', "_"), toml_to_py(py, &v)?)?;
        }
    }
    out.set_item("config", config)?;
    if let Some(traj) = &outcome.trajectory {
        let chain = massmuscle::protocol::length::chain_of(&plan);
        if let Some(req) = &traj.requested {
            out.set_item(
                "requested",
                series_dict(py, &chain, req, plan.muscle.optimal_length)?,
            )?;
        }
        out.update(series_dict(py, &chain, traj, plan.muscle.optimal_length)?.as_mapping())?;
    }
    Ok(out)
}

/// The time series of `traj` as a dict of numpy arrays (the names of
/// `massmuscle.Result`).
fn series_dict<'py>(
    py: Python<'py>,
    chain: &massmuscle::Chain,
    traj: &massmuscle::protocol::Trajectory,
    optimal_length: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    let s = timeseries::series(chain, traj, optimal_length);
    let rows = s.len();
    let grid = |data: Vec<f64>, cols: usize| {
        Array2::from_shape_vec((rows, cols), data)
            .expect("shape")
            .into_pyarray(py)
    };
    let line = |data: Vec<f64>| PyArray1::from_vec(py, data);
    // Python's `work` columns: active, passive, load, damping (NaN when
    // the energy terms were not integrated).
    out.set_item("t", line(s.t))?;
    out.set_item("x", grid(s.x, s.masses))?;
    out.set_item("v", grid(s.v, s.masses))?;
    out.set_item("a", grid(s.a, s.masses))?;
    out.set_item("segment_strain", grid(s.segment_strain, s.segments))?;
    out.set_item("segment_force", grid(s.segment_force, s.segments))?;
    out.set_item("work", grid(s.work, work::COUNT))?;
    out.set_item("length", line(s.length))?;
    out.set_item("strain_rate", line(s.strain_rate))?;
    out.set_item("kinetic_energy", line(s.kinetic_energy))?;
    out.set_item("end_force", line(s.end_force))?;
    out.set_item("fixed_end_force", line(s.fixed_end_force))?;
    out.set_item("work_on_driven_point", line(s.work_on_driven_point))?;
    out.set_item("metabolic_energy", line(s.metabolic_energy))?;
    match s.excitation {
        Some((u, a)) => {
            out.set_item("excitation", line(u))?;
            out.set_item("activation", line(a))?;
        }
        None => {
            out.set_item("excitation", py.None())?;
            out.set_item("activation", py.None())?;
        }
    }
    match s.tendon_strain {
        Some(e) => out.set_item("tendon_strain", line(e))?,
        None => out.set_item("tendon_strain", py.None())?,
    }
    Ok(out)
}

/// Converts a Python value of key `key` (a simulate keyword or a sweep
/// spec entry) into TOML: bools, ints, floats, strings, paths, dicts and
/// other mappings, lists and other iterables, numpy scalars and arrays.
/// An unsupported type is a `TypeError`.
fn to_toml(key: &str, v: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        return Ok(toml::Value::Integer(v.extract()?));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    // numpy scalars and arrays: their Python equivalents.
    if v.hasattr("dtype")? && v.hasattr("tolist")? {
        return to_toml(key, &v.call_method0("tolist")?);
    }
    // os.PathLike
    if v.hasattr("__fspath__")? {
        if let Ok(s) = v.call_method0("__fspath__")?.extract::<String>() {
            return Ok(toml::Value::String(s));
        }
    }
    let items = if let Ok(d) = v.cast::<PyDict>() {
        Some(d.items())
    } else if v.hasattr("items")? && v.hasattr("keys")? {
        v.call_method0("items")?.extract().ok()
    } else {
        None
    };
    if let Some(items) = items {
        let mut t = toml::Table::new();
        for item in items.iter() {
            let (k, value): (Bound<'_, PyAny>, Bound<'_, PyAny>) = item.extract()?;
            let k: String = k.extract().map_err(|_| {
                PyTypeError::new_err(format!("`{key}`: mapping keys must be strings"))
            })?;
            t.insert(k.clone(), to_toml(&format!("{key}.{k}"), &value)?);
        }
        return Ok(toml::Value::Table(t));
    }
    if let Ok(iter) = v.try_iter() {
        let items: PyResult<Vec<toml::Value>> = iter.map(|i| to_toml(key, &i?)).collect();
        return Ok(toml::Value::Array(items?));
    }
    // other numbers
    if let Ok(x) = v.extract::<f64>() {
        return Ok(toml::Value::Float(x));
    }
    Err(PyTypeError::new_err(format!(
        "`{key}`: unsupported value type {}",
        v.get_type().name()?
    )))
}

/// A TOML value as the Python value it stands for.
fn toml_to_py<'py>(py: Python<'py>, v: &toml::Value) -> PyResult<Bound<'py, PyAny>> {
    use toml::Value as V;
    Ok(match v {
        V::String(s) => s.into_pyobject(py)?.into_any(),
        V::Integer(i) => i.into_pyobject(py)?.into_any(),
        V::Float(f) => f.into_pyobject(py)?.into_any(),
        V::Boolean(b) => PyBool::new(py, *b).to_owned().into_any(),
        V::Datetime(d) => d.to_string().into_pyobject(py)?.into_any(),
        V::Array(items) => {
            let list = PyList::empty(py);
            for item in items {
                list.append(toml_to_py(py, item)?)?;
            }
            list.into_any()
        }
        V::Table(t) => {
            let d = PyDict::new(py);
            for (k, item) in t {
                d.set_item(k, toml_to_py(py, item)?)?;
            }
            d.into_any()
        }
    })
}

/// A column of key `name`'s values (as the runner writes them, text) in
/// the key's own type: int64 for integer keys, float64 for numbers, bool,
/// else a list of strings.
fn typed_column<'py>(py: Python<'py>, name: &str, texts: &[String]) -> PyResult<Bound<'py, PyAny>> {
    let kind = key(name).map(|k| k.kind);
    let floats: Option<Vec<f64>> = texts.iter().map(|t| t.parse::<f64>().ok()).collect();
    Ok(match (kind, floats) {
        (Some(KeyKind::Integer), Some(f)) if f.iter().all(|x| x.fract() == 0.0) => {
            PyArray1::from_vec(py, f.iter().map(|&x| x as i64).collect::<Vec<i64>>()).into_any()
        }
        (Some(KeyKind::Float | KeyKind::Integer | KeyKind::FloatOrWord(_)), Some(f)) => {
            PyArray1::from_vec(py, f).into_any()
        }
        (Some(KeyKind::Bool), _) if texts.iter().all(|t| t == "true" || t == "false") => {
            PyArray1::from_vec(py, texts.iter().map(|t| t == "true").collect::<Vec<bool>>())
                .into_any()
        }
        _ => PyList::new(py, texts)?.into_any(),
    })
}

/// The table of `results` as a dict of columns: the swept keys (in their
/// types), then the keys `spec` holds fixed (constant columns), the mass,
/// the simulation, the metric columns, status and message.
fn results_to_py<'py>(
    py: Python<'py>,
    results: &[PointResult],
    spec: Option<&SweepSpec>,
) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    if let Some(first) = results.first() {
        for (k, (key, _)) in first.coordinates.iter().enumerate() {
            let col: Vec<String> = results.iter().map(|r| r.coordinates[k].1.clone()).collect();
            out.set_item(key, typed_column(py, key, &col)?)?;
        }
    }
    if let Some(spec) = spec {
        for (k, v) in &spec.fixed {
            if out.contains(k)? {
                continue;
            }
            let text = massmuscle::study::spec::value_text(v);
            out.set_item(k, typed_column(py, k, &vec![text; results.len()])?)?;
        }
    }
    let num = |f: &dyn Fn(&PointResult) -> Option<f64>| -> Vec<f64> {
        results.iter().map(|r| f(r).unwrap_or(f64::NAN)).collect()
    };
    out.set_item("mass_kg", PyArray1::from_vec(py, num(&|r| Some(r.mass_kg))))?;
    out.set_item(
        "simulation",
        PyList::new(py, results.iter().map(|r| r.simulation.clone()))?,
    )?;
    // The metric columns of every kind of protocol in the sweep, as in the
    // CSV table (NaN where a point has no value).
    let kinds: std::collections::BTreeSet<MetricKind> = results.iter().map(|r| r.kind).collect();
    for kind in kinds {
        for (c, column) in kind.columns().iter().enumerate() {
            let values = num(&|r| if r.kind == kind { r.row()[c] } else { None });
            out.set_item(column.name, PyArray1::from_vec(py, values))?;
        }
    }
    out.set_item(
        "status",
        PyList::new(py, results.iter().map(|r| r.status.as_str()))?,
    )?;
    out.set_item(
        "message",
        PyList::new(py, results.iter().map(|r| r.message.clone()))?,
    )?;
    Ok(out)
}

/// Runs a sweep spec (TOML text, or a dict of keys to values / lists /
/// {start, stop, step}) into `out`; returns the table as a dict of columns.
/// With `shard=(i, n)`, runs only shard i of n into `out/shards/i-of-n/`
/// and returns that shard's rows.
#[pyfunction]
#[pyo3(signature = (spec, out, jobs=None, force=false, shard=None, callback=None))]
fn sweep<'py>(
    py: Python<'py>,
    spec: &Bound<'py, PyAny>,
    out: PathBuf,
    jobs: Option<i64>,
    force: bool,
    shard: Option<(i64, i64)>,
    callback: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let jobs = jobs_arg(jobs)?;
    let table = if let Ok(text) = spec.extract::<String>() {
        text.parse::<toml::Table>().map_err(|e| {
            PyValueError::new_err(format!(
                "invalid value for `spec`: {} (allowed: TOML text)",
                e.to_string().trim()
            ))
        })?
    } else if let Ok(d) = spec.cast::<PyDict>() {
        match to_toml("spec", d.as_any())? {
            toml::Value::Table(t) => t,
            _ => unreachable!("a dict converts to a table"),
        }
    } else {
        return Err(PyTypeError::new_err("spec must be TOML text or a dict"));
    };
    let text = toml::to_string(&table).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let parsed = SweepSpec::from_table(table).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let opts = SweepOptions {
        jobs,
        force,
        table_name: String::new(),
    };
    if let Some((index, count)) = shard {
        let bad = || {
            PyValueError::new_err(format!(
                "invalid value for `shard`: ({index}, {count}) (allowed: (i, n) with 0 <= i < n <= {MAX_SHARDS})"
            ))
        };
        let (i, n) = (
            usize::try_from(index).map_err(|_| bad())?,
            usize::try_from(count).map_err(|_| bad())?,
        );
        let shard = Shard::new(i, n).map_err(|_| bad())?;
        let work = ShardWork::Sweep { spec_path: None };
        let report = interruptible(py, Names::Toml, None, callback, |p| {
            run_shard(&parsed, &text, &out, shard, &work, &opts, &|d, t| {
                p.set(d, t)
            })
        })?;
        return results_to_py(py, &report.results, Some(&parsed));
    }
    let report = interruptible(py, Names::Toml, None, callback, |p| {
        run_sweep(&parsed, &text, &out, &opts, &|d, t| p.set(d, t))
    })?;
    results_to_py(py, &report.results, Some(&parsed))
}

/// Merges the shards in `dirs` (sweep folders holding `shards/`, or shard
/// folders) into `out` (default: the first sweep folder); returns the table
/// as a dict of columns. Mixed specs, missing or duplicated points raise
/// `ValueError` naming them and the commands that run what is missing.
#[pyfunction]
#[pyo3(signature = (dirs, out=None))]
fn merge<'py>(
    py: Python<'py>,
    dirs: Vec<PathBuf>,
    out: Option<PathBuf>,
) -> PyResult<Bound<'py, PyDict>> {
    let report = interruptible(py, Names::Toml, None, None, |_| {
        merge_shards(&dirs, out.as_deref())
    })?;
    let spec = std::fs::read_to_string(report.out.join(massmuscle::study::runner::SPEC_COPY))
        .ok()
        .and_then(|text| SweepSpec::parse(&text).ok());
    results_to_py(py, &report.results, spec.as_ref())
}

/// Runs the whole study into `out`; returns the table as a dict of columns.
#[pyfunction]
#[pyo3(signature = (out, masses=16, jobs=None, force=false, callback=None))]
fn study<'py>(
    py: Python<'py>,
    out: PathBuf,
    masses: i64,
    jobs: Option<i64>,
    force: bool,
    callback: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let jobs = jobs_arg(jobs)?;
    if masses < 2 {
        return Err(PyValueError::new_err(format!("invalid value for `masses`: {masses} (allowed: an integer >= 2 (the fixed mass counts))")));
    }
    let opts = SweepOptions {
        jobs,
        force,
        table_name: String::new(),
    };
    let report = interruptible(py, Names::Toml, None, callback, |p| {
        run_study(&out, masses as usize, &opts, &|d, t| p.set(d, t))
    })?;
    let spec = SweepSpec::parse(&massmuscle::study::study_spec(masses as usize)).ok();
    results_to_py(py, &report.sweep.results, spec.as_ref())
}

fn map_array<'py>(
    py: Python<'py>,
    x: PyReadonlyArray1<'py, f64>,
    f: impl Fn(f64) -> f64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let values: Vec<f64> = x.as_array().iter().map(|&v| f(v)).collect();
    Ok(PyArray1::from_vec(py, values))
}

/// Active force-strain curve Fa(eps) of the study (dimensionless); strains
/// at or below -1 give NaN.
#[pyfunction]
fn active_force_length<'py>(
    py: Python<'py>,
    strain: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let fa = ActiveForceLength::default();
    map_array(
        py,
        strain,
        |e| if e > -1.0 { fa.value(e) } else { f64::NAN },
    )
}

/// Force-strain-rate curve Fv(epsdot) for epsdot0 (1/s, < 0) and k.
#[pyfunction]
fn force_velocity<'py>(
    py: Python<'py>,
    strain_rate: PyReadonlyArray1<'py, f64>,
    epsdot0: f64,
    curvature: f64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    massmuscle::Fibre::custom(epsdot0, curvature)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let fv = ForceVelocity::new(epsdot0, curvature);
    map_array(py, strain_rate, |r| fv.value(r))
}

/// Passive force-strain curve Fp(eps) of the study (dimensionless).
#[pyfunction]
fn passive_force_length<'py>(
    py: Python<'py>,
    strain: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let fp = PassiveForceLength::default();
    map_array(py, strain, |e| fp.value(e))
}

/// The compiled core of the `massmuscle` package.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", massmuscle::VERSION)?;
    // Load NumPy's C API now: loaded lazily, a Ctrl-C pending at the first
    // array would make the loading fail inside a call (a panic).
    let _ = PyArray1::<f64>::zeros(m.py(), 0, false);
    m.add_function(wrap_pyfunction!(keys, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(force_velocity_curve, m)?)?;
    m.add_function(wrap_pyfunction!(sweep, m)?)?;
    m.add_function(wrap_pyfunction!(study, m)?)?;
    m.add_function(wrap_pyfunction!(merge, m)?)?;
    m.add_function(wrap_pyfunction!(active_force_length, m)?)?;
    m.add_function(wrap_pyfunction!(force_velocity, m)?)?;
    m.add_function(wrap_pyfunction!(passive_force_length, m)?)?;
    Ok(())
}
