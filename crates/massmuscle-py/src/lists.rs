//! The lists the Python package reads from the library instead of copying
//! them (issue 20 item 7): the metrics of every protocol with their units,
//! the statuses with their meaning, and the time series of a `Result` with
//! their units and dimensions. Each list is tied to the Rust definition it
//! describes so that it cannot drift: the metric names are the serde field
//! names of sample metrics (struct literals, so a new field does not
//! compile until it is here), the units those of the library's table
//! columns, and [`SERIES`] is the one list `series_dict` fills.

use massmuscle::protocol::metrics::{
    Energetics, IsometricMetrics, LengthControlMetrics, MetricKind, ShorteningMetrics,
    WorkLoopMetrics,
};
use massmuscle::protocol::{Metrics, Status};

/// One metric of the summary (`Result.metrics`, `summary.json`).
#[derive(Debug, Clone, PartialEq)]
pub struct MetricInfo {
    /// Field name in the summary and in `Result.metrics`.
    pub name: String,
    /// SI unit (`1`: dimensionless).
    pub unit: String,
    /// Which metrics it belongs to: `shortening`, `work_loop`,
    /// `isometric`, `length_control` or `energetics` (every
    /// length-controlled run).
    pub kind: &'static str,
    /// One value per whole cycle (a list) rather than one number.
    pub per_cycle: bool,
}

/// A sample of every kind of metrics, every field set (struct literals:
/// adding a field to the library fails to compile here until it is listed).
fn samples() -> Vec<(&'static str, MetricKind, serde_json::Value)> {
    let to_json = |m: &Metrics| serde_json::to_value(m).expect("metrics serialize");
    let shortening = Metrics::Shortening(ShorteningMetrics {
        status: Status::Ok,
        max_strain_rate: 0.0,
        max_strain_rate_ratio: 0.0,
        t_peak: 0.0,
        length_at_peak: 0.0,
        prestretch: Some(0.0),
        prestretch_residual: Some(0.0),
        massless_strain_rate: Some(0.0),
        massless_ratio: Some(0.0),
    });
    let work_loop = Metrics::WorkLoop(WorkLoopMetrics {
        work_per_cycle_j: vec![0.0],
        mass_specific_work_per_cycle_j_per_kg: vec![0.0],
        mean_power_per_cycle_w: vec![0.0],
        metabolic_energy_per_cycle_j: vec![0.0],
        efficiency_per_cycle: vec![Some(0.0)],
    });
    let isometric = Metrics::Isometric(IsometricMetrics {
        peak_end_force_n: 0.0,
        t_peak_end_force: 0.0,
        force_rise_time_50_s: Some(0.0),
        force_rise_time_90_s: Some(0.0),
    });
    let length_control = Metrics::LengthControl(LengthControlMetrics {
        max_end_force_n: 0.0,
        min_end_force_n: 0.0,
        final_end_force_n: 0.0,
    });
    let energetics = Energetics {
        work_j: 0.0,
        metabolic_energy_j: 0.0,
        efficiency: Some(0.0),
    };
    vec![
        ("shortening", MetricKind::Shortening, to_json(&shortening)),
        ("work_loop", MetricKind::WorkLoop, to_json(&work_loop)),
        ("isometric", MetricKind::Isometric, to_json(&isometric)),
        (
            "length_control",
            MetricKind::LengthControl,
            to_json(&length_control),
        ),
        (
            "energetics",
            MetricKind::LengthControl,
            serde_json::to_value(energetics).expect("energetics serialize"),
        ),
    ]
}

/// The unit of summary field `name` of metrics `kind`: that of the table
/// column of the same name, or for a per-cycle list (`X_per_cycle_Y`) that
/// of the table's last-cycle column (`X_last_cycle_Y`). A field without a
/// column is named by the caller's error.
fn unit_of(kind: MetricKind, name: &str) -> Option<&'static str> {
    let columns = kind.columns();
    let find = |n: &str| columns.iter().find(|c| c.name == n).map(|c| c.unit);
    find(name).or_else(|| find(&name.replace("per_cycle", "last_cycle")))
}

/// Every metric of every protocol, in the library's field order. The
/// status and the fields without a table column (the shortening run's
/// prestretch, residual and massless comparison, whose units are stated
/// here) aside, every unit is the table column's; a field with neither
/// gets the unit "" (python/tests/test_edges.py fails on it), rather than
/// a panic that would stop the package from importing.
pub fn metrics() -> Vec<MetricInfo> {
    let mut out = Vec::new();
    for (kind_name, kind, sample) in samples() {
        let serde_json::Value::Object(fields) = sample else {
            unreachable!("metrics serialize to objects")
        };
        for (name, value) in fields {
            if name == "kind" || name == "status" {
                continue;
            }
            let unit = match name.as_str() {
                // The summary's unit of the prestretch (and the table's of
                // `prestretch_used`) is "strain".
                "prestretch" => "strain",
                "prestretch_residual" | "massless_ratio" => "1",
                "massless_strain_rate" => "1/s",
                other => unit_of(kind, other).unwrap_or(""),
            };
            out.push(MetricInfo {
                per_cycle: value.is_array(),
                name,
                unit: unit.to_string(),
                kind: kind_name,
            });
        }
    }
    out
}

/// Every status a run or a sweep point can have, with what it means.
pub fn statuses() -> Vec<(&'static str, &'static str)> {
    [
        Status::Ok,
        Status::PeakNotInterior,
        Status::NoShortening,
        Status::Unreachable,
        Status::Failed,
    ]
    .into_iter()
    .map(|s| (s.as_str(), status_message(s)))
    .collect()
}

/// What status `s` means (no wildcard: a new status does not compile until
/// it is described here, and [`statuses`] lists it).
fn status_message(s: Status) -> &'static str {
    match s {
        Status::Ok => "the run ended normally",
        Status::PeakNotInterior => {
            "no interior peak before the run stopped: the metrics are those at its end"
        }
        Status::NoShortening => "the free end never moved towards the fixed end",
        Status::Unreachable => {
            "no prestretch in (0, 0.5] puts the peak at L0: the metrics are the best found"
        }
        Status::Failed => "the simulation of this point failed (see its message)",
    }
}

/// One time series of a `Result`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeriesInfo {
    /// Attribute of `Result` (and key of `_core.simulate`'s dict).
    pub name: &'static str,
    /// SI unit (`1`: dimensionless).
    pub unit: &'static str,
    /// Dimensions after `time`: `mass`, `segment` or `work_term`.
    pub dims: &'static [&'static str],
    /// Whether the series may be absent (None) for a model without it.
    pub optional: bool,
    /// The column(s) of the CLI's `timeseries.csv` that hold it (`{p}` a
    /// 1-based mass number), or `segments.csv`'s.
    pub csv: &'static str,
}

const fn s(
    name: &'static str,
    unit: &'static str,
    dims: &'static [&'static str],
    optional: bool,
    csv: &'static str,
) -> SeriesInfo {
    SeriesInfo {
        name,
        unit,
        dims,
        optional,
        csv,
    }
}

/// The time series of a `Result`, in the order `series_dict` sets them;
/// `csv` maps each to the CLI's files (docs/python.md prints this table).
pub const SERIES: &[SeriesInfo] = &[
    s("t", "s", &[], false, "timeseries.csv time_s"),
    s("x", "m", &["mass"], false, "timeseries.csv x{p}_m"),
    s("v", "m/s", &["mass"], false, "timeseries.csv v{p}_m_per_s"),
    s(
        "a",
        "m/s^2",
        &["mass"],
        false,
        "timeseries.csv a{p}_m_per_s2",
    ),
    s(
        "segment_strain",
        "1",
        &["segment"],
        false,
        "segments.csv strain{n}",
    ),
    s(
        "segment_force",
        "N",
        &["segment"],
        false,
        "segments.csv force{n}_n",
    ),
    s(
        "work",
        "J",
        &["work_term"],
        false,
        "timeseries.csv work_active_j, work_passive_j, work_load_j, work_damping_j",
    ),
    s("length", "m", &[], false, "timeseries.csv length_m"),
    s(
        "strain_rate",
        "1/s",
        &[],
        false,
        "timeseries.csv strain_rate_per_s",
    ),
    s(
        "kinetic_energy",
        "J",
        &[],
        false,
        "timeseries.csv kinetic_energy_j",
    ),
    s("end_force", "N", &[], false, "timeseries.csv end_force_n"),
    s(
        "fixed_end_force",
        "N",
        &[],
        false,
        "timeseries.csv fixed_end_force_n",
    ),
    s(
        "work_on_driven_point",
        "J",
        &[],
        false,
        "timeseries.csv work_j",
    ),
    s(
        "metabolic_energy",
        "J",
        &[],
        false,
        "timeseries.csv metabolic_energy_j",
    ),
    s("excitation", "1", &[], true, "timeseries.csv excitation"),
    s("activation", "1", &[], true, "timeseries.csv activation"),
    s(
        "tendon_strain",
        "1",
        &[],
        true,
        "timeseries.csv tendon_strain",
    ),
];

/// The entry of series `name` (a name not in [`SERIES`] is a bug of this
/// crate, caught by every test that runs a simulation).
pub fn series_info(name: &str) -> &'static SeriesInfo {
    SERIES
        .iter()
        .find(|s| s.name == name)
        .unwrap_or_else(|| panic!("series {name} is not in SERIES"))
}
