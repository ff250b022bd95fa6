//! Python bindings (`massmuscle._core`). Parsing and conversion only: the
//! physics is the `massmuscle` library's. The GIL is released while
//! simulating, and a panic is turned into `SimulationError` here rather
//! than crossing into Python.

use massmuscle::config::{PrestretchSetting, ProtocolKind, SimulationConfig};
use massmuscle::model::{ActiveForceLength, ForceVelocity, PassiveForceLength};
use massmuscle::study::{run_study, run_sweep, PointResult, SweepOptions, SweepSpec};
use massmuscle::{Chain, Error};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray1};
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString};
use std::path::PathBuf;

create_exception!(
    _core,
    SimulationError,
    PyRuntimeError,
    "A simulation that could not be completed (attributes: t in s, segment or None)."
);

fn to_py_err(py: Python<'_>, e: Error) -> PyErr {
    match e {
        Error::Config(c) => PyValueError::new_err(c.to_string()),
        Error::Simulation(s) => {
            let err = SimulationError::new_err(s.to_string());
            let value = err.value(py);
            let _ = value.setattr("t", s.t);
            let _ = value.setattr("segment", s.segment);
            err
        }
        other => PyRuntimeError::new_err(other.to_string()),
    }
}

/// Runs `f` without the GIL, turning a panic into an error.
fn detached<T: Send>(py: Python<'_>, f: impl FnOnce() -> Result<T, Error> + Send) -> PyResult<T> {
    let result = py.detach(|| std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)));
    match result {
        Ok(r) => r.map_err(|e| to_py_err(py, e)),
        Err(_) => Err(SimulationError::new_err(
            "internal error (a panic in the simulator); please report it",
        )),
    }
}

fn non_negative(field: &str, v: Option<i64>) -> Result<Option<usize>, Error> {
    match v {
        Some(x) if x < 0 => {
            Err(
                massmuscle::ConfigError::new(field, x, "an integer >= 2 (the fixed mass counts)")
                    .into(),
            )
        }
        Some(x) => Ok(Some(x as usize)),
        None => Ok(None),
    }
}

/// `"auto"`, a number, or None.
fn prestretch_setting(
    p: Option<&Bound<'_, PyAny>>,
) -> PyResult<Result<Option<PrestretchSetting>, Error>> {
    let Some(p) = p.filter(|p| !p.is_none()) else {
        return Ok(Ok(None));
    };
    if let Ok(s) = p.extract::<String>() {
        return Ok(s
            .parse::<PrestretchSetting>()
            .map(Some)
            .map_err(Error::from));
    }
    if let Ok(x) = p.extract::<f64>() {
        return Ok(Ok(Some(PrestretchSetting::Fixed(x))));
    }
    Err(PyTypeError::new_err(
        "prestretch must be \"auto\", a float, or None",
    ))
}

/// Runs one simulation; returns a dict of numpy arrays and the summary
/// JSON text. See `massmuscle.simulate` for the arguments and units.
#[pyfunction]
#[pyo3(signature = (fibre=None, activation=None, scale=None, mass=None, masses=None, load=None,
    protocol=None, prestretch=None, rtol=None, atol=None, t_end=None, epsdot0=None, curvature=None,
    strain_limit=None, time_limit=None, max_steps=None, record=true))]
#[allow(clippy::too_many_arguments)]
fn simulate<'py>(
    py: Python<'py>,
    fibre: Option<String>,
    activation: Option<f64>,
    scale: Option<f64>,
    mass: Option<f64>,
    masses: Option<i64>,
    load: Option<f64>,
    protocol: Option<String>,
    prestretch: Option<&Bound<'py, PyAny>>,
    rtol: Option<f64>,
    atol: Option<f64>,
    t_end: Option<f64>,
    epsdot0: Option<f64>,
    curvature: Option<f64>,
    strain_limit: Option<f64>,
    time_limit: Option<f64>,
    max_steps: Option<i64>,
    record: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let prestretch = prestretch_setting(prestretch)?;
    let build = || -> Result<massmuscle::config::SimulationPlan, Error> {
        let config = SimulationConfig {
            fibre,
            epsdot0,
            curvature,
            activation,
            scale,
            mass,
            masses: non_negative("masses", masses)?,
            load,
            rtol,
            atol,
            t_end,
            time_limit,
            strain_limit,
            protocol: protocol
                .as_deref()
                .map(str::parse::<ProtocolKind>)
                .transpose()?,
            prestretch: prestretch?,
            max_steps: non_negative("max-steps", max_steps)?,
            ..Default::default()
        };
        Ok(config.resolve()?)
    };
    let plan = build().map_err(|e| to_py_err(py, e))?;
    let start = std::time::Instant::now();
    let outcome = detached(py, || {
        massmuscle::simulate(&plan, record).map_err(Error::from)
    })?;
    let wall = start.elapsed().as_secs_f64();
    let out = PyDict::new(py);
    let summary = massmuscle::output::summary::summary_json(&outcome, wall);
    out.set_item("summary", serde_json::to_string(&summary).expect("JSON"))?;
    if let Some(traj) = &outcome.trajectory {
        let chain = Chain::new(&plan.muscle);
        let (rows, n) = (traj.len(), chain.masses);
        let (mut x, mut v, mut a) = (
            vec![0.0; rows * n],
            vec![0.0; rows * n],
            vec![0.0; rows * n],
        );
        let (mut length, mut rate, mut ke) = (vec![0.0; rows], vec![0.0; rows], vec![0.0; rows]);
        let mut work = vec![0.0; rows * 3];
        let mut strain = vec![0.0; rows * (n - 1)];
        let mut force = vec![0.0; rows * (n - 1)];
        for k in 0..rows {
            let (y, dy) = (traj.state(k), traj.derivative(k));
            for p in 1..n {
                x[k * n + p] = y[2 * (p - 1)];
                v[k * n + p] = y[2 * (p - 1) + 1];
                a[k * n + p] = dy[2 * (p - 1) + 1];
            }
            for i in 0..n - 1 {
                let (e, r) = chain.segment_kinematics(y, i);
                strain[k * (n - 1) + i] = e;
                force[k * (n - 1) + i] = chain.segment_force(e, r).force;
            }
            length[k] = chain.length(y);
            rate[k] = chain.end_velocity(y) / plan.muscle.optimal_length;
            ke[k] = chain.kinetic_energy(y);
            work[3 * k..3 * k + 3].copy_from_slice(&traj.work[k]);
        }
        let grid = |data: Vec<f64>, cols: usize| {
            Array2::from_shape_vec((rows, cols), data)
                .expect("shape")
                .into_pyarray(py)
        };
        out.set_item("t", PyArray1::from_vec(py, traj.t.clone()))?;
        out.set_item("x", grid(x, n))?;
        out.set_item("v", grid(v, n))?;
        out.set_item("a", grid(a, n))?;
        out.set_item("segment_strain", grid(strain, n - 1))?;
        out.set_item("segment_force", grid(force, n - 1))?;
        out.set_item("work", grid(work, 3))?;
        out.set_item("length", PyArray1::from_vec(py, length))?;
        out.set_item("strain_rate", PyArray1::from_vec(py, rate))?;
        out.set_item("kinetic_energy", PyArray1::from_vec(py, ke))?;
    }
    Ok(out)
}

/// Converts a Python value of a sweep spec into TOML.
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
    if let Ok(d) = v.cast::<PyDict>() {
        let mut t = toml::Table::new();
        for (k, item) in d.iter() {
            let k: String = k.extract()?;
            t.insert(k.clone(), to_toml(&format!("{key}.{k}"), &item)?);
        }
        return Ok(toml::Value::Table(t));
    }
    if let Ok(iter) = v.try_iter() {
        let items: PyResult<Vec<toml::Value>> = iter.map(|i| to_toml(key, &i?)).collect();
        return Ok(toml::Value::Array(items?));
    }
    // numpy scalars and other numbers
    if let Ok(x) = v.extract::<f64>() {
        return Ok(toml::Value::Float(x));
    }
    Err(PyTypeError::new_err(format!(
        "sweep key `{key}`: unsupported value type {}",
        v.get_type().name()?
    )))
}

fn results_to_py<'py>(py: Python<'py>, results: &[PointResult]) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    if let Some(first) = results.first() {
        for (k, (key, _)) in first.coordinates.iter().enumerate() {
            let col: Vec<String> = results.iter().map(|r| r.coordinates[k].1.clone()).collect();
            out.set_item(key, PyList::new(py, col)?)?;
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
    out.set_item("prestretch", PyArray1::from_vec(py, num(&|r| r.prestretch)))?;
    out.set_item(
        "max_strain_rate",
        PyArray1::from_vec(py, num(&|r| r.max_strain_rate)),
    )?;
    out.set_item(
        "max_strain_rate_ratio",
        PyArray1::from_vec(py, num(&|r| r.max_strain_rate_ratio)),
    )?;
    out.set_item("t_peak", PyArray1::from_vec(py, num(&|r| r.t_peak)))?;
    out.set_item(
        "length_at_peak",
        PyArray1::from_vec(py, num(&|r| r.length_at_peak)),
    )?;
    out.set_item(
        "status",
        PyList::new(py, results.iter().map(|r| r.status.clone()))?,
    )?;
    out.set_item(
        "message",
        PyList::new(py, results.iter().map(|r| r.message.clone()))?,
    )?;
    Ok(out)
}

/// Runs a sweep spec (TOML text, or a dict of keys to values / lists /
/// {start, stop, step}) into `out`; returns the table as a dict of columns.
#[pyfunction]
#[pyo3(signature = (spec, out, jobs=None, force=false))]
fn sweep<'py>(
    py: Python<'py>,
    spec: &Bound<'py, PyAny>,
    out: PathBuf,
    jobs: Option<usize>,
    force: bool,
) -> PyResult<Bound<'py, PyDict>> {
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
    if jobs == Some(0) {
        return Err(PyValueError::new_err(
            "invalid value for `jobs`: 0 (allowed: an integer >= 1)",
        ));
    }
    let text = toml::to_string(&table).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let parsed = SweepSpec::from_table(table).map_err(|e| PyValueError::new_err(e.to_string()))?;
    let opts = SweepOptions {
        jobs,
        force,
        table_name: String::new(),
    };
    let report = detached(py, || run_sweep(&parsed, &text, &out, &opts, &|_, _| {}))?;
    results_to_py(py, &report.results)
}

/// Runs the whole study into `out`; returns the table as a dict of columns.
#[pyfunction]
#[pyo3(signature = (out, masses=16, jobs=None, force=false))]
fn study<'py>(
    py: Python<'py>,
    out: PathBuf,
    masses: i64,
    jobs: Option<usize>,
    force: bool,
) -> PyResult<Bound<'py, PyDict>> {
    if masses < 2 {
        return Err(PyValueError::new_err(format!("invalid value for `masses`: {masses} (allowed: an integer >= 2 (the fixed mass counts))")));
    }
    if jobs == Some(0) {
        return Err(PyValueError::new_err(
            "invalid value for `jobs`: 0 (allowed: an integer >= 1)",
        ));
    }
    let opts = SweepOptions {
        jobs,
        force,
        table_name: String::new(),
    };
    let report = detached(py, || run_study(&out, masses as usize, &opts, &|_, _| {}))?;
    results_to_py(py, &report.sweep.results)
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
    m.add("SimulationError", m.py().get_type::<SimulationError>())?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(sweep, m)?)?;
    m.add_function(wrap_pyfunction!(study, m)?)?;
    m.add_function(wrap_pyfunction!(active_force_length, m)?)?;
    m.add_function(wrap_pyfunction!(force_velocity, m)?)?;
    m.add_function(wrap_pyfunction!(passive_force_length, m)?)?;
    Ok(())
}
