//! Time series of one simulation: `timeseries.csv` (every mass),
//! `segments.csv` (every segment) and `timeseries.sto` (OpenSim storage).

use super::{finite, SIGN_CONVENTION};
use crate::error::Error;
use crate::model::chain::work;
use crate::model::Chain;
use crate::protocol::Trajectory;

/// One row of derived quantities per sample.
struct Columns {
    names: Vec<String>,
    rows: Vec<Vec<f64>>,
}

fn mass_columns(chain: &Chain, traj: &Trajectory, l0_muscle: f64) -> Columns {
    let n = chain.masses;
    let mut names = vec!["time_s".to_string()];
    for p in 1..=n {
        names.push(format!("x{p}_m"));
        names.push(format!("v{p}_m_per_s"));
        names.push(format!("a{p}_m_per_s2"));
    }
    for extra in [
        "length_m",
        "strain_rate_per_s",
        "kinetic_energy_j",
        "work_active_j",
        "work_passive_j",
        "work_load_j",
    ] {
        names.push(extra.to_string());
    }
    // Columns of the extensions appear only when the model has them, so
    // the study's files keep their layout.
    let damping = chain.has_damping();
    let dynamics = chain.dynamics().is_some();
    if damping {
        names.push("work_damping_j".into());
    }
    if dynamics {
        names.push("excitation".into());
        names.push("activation".into());
    }
    let rows = (0..traj.len())
        .map(|k| {
            let (y, dy) = (traj.state(k), traj.derivative(k));
            let mut row = vec![traj.t[k], 0.0, 0.0, 0.0];
            for p in 1..n {
                row.extend([y[2 * (p - 1)], y[2 * (p - 1) + 1], dy[2 * (p - 1) + 1]]);
            }
            let w = traj.quadratures_at(k);
            row.extend([
                chain.length(y),
                chain.end_velocity(y) / l0_muscle,
                chain.kinetic_energy(y),
                w[work::ACTIVE],
                w[work::PASSIVE],
                w[work::LOAD],
            ]);
            if damping {
                row.push(w[work::DAMPING]);
            }
            if dynamics {
                row.push(traj.input[k]);
                row.push(chain.activation_level(y));
            }
            row
        })
        .collect();
    Columns { names, rows }
}

fn segment_columns(chain: &Chain, traj: &Trajectory) -> Columns {
    let mut names = vec!["time_s".to_string()];
    for i in 1..=chain.segments() {
        names.push(format!("strain{i}"));
        names.push(format!("strain_rate{i}_per_s"));
        names.push(format!("force{i}_n"));
    }
    let rows = (0..traj.len())
        .map(|k| {
            let y = traj.state(k);
            let mut row = vec![traj.t[k]];
            for (i, sf) in chain.segment_forces(y).iter().enumerate() {
                let (e, r) = chain.segment_kinematics(y, i);
                row.extend([e, r, sf.force]);
            }
            row
        })
        .collect();
    Columns { names, rows }
}

fn to_csv(cols: &Columns, title: &str) -> Result<String, Error> {
    let mut out = format!(
        "# massmuscle {} {title}; {SIGN_CONVENTION}\n",
        crate::VERSION
    );
    out.push_str(&cols.names.join(","));
    out.push('\n');
    for row in &cols.rows {
        let cells: Result<Vec<String>, Error> = row.iter().map(|x| finite(*x, title)).collect();
        out.push_str(&cells?.join(","));
        out.push('\n');
    }
    Ok(out)
}

/// `timeseries.csv`: time; x, v, a of every mass (mass 1 is fixed); muscle
/// length; muscle strain rate; kinetic energy; cumulative work.
pub fn timeseries_csv(
    chain: &Chain,
    traj: &Trajectory,
    optimal_length: f64,
) -> Result<String, Error> {
    to_csv(
        &mass_columns(chain, traj, optimal_length),
        "time series of every point mass",
    )
}

/// `segments.csv`: strain, strain rate and tensile force of every segment.
pub fn segments_csv(chain: &Chain, traj: &Trajectory) -> Result<String, Error> {
    to_csv(
        &segment_columns(chain, traj),
        "time series of every segment",
    )
}

/// `timeseries.sto`: the same columns as `timeseries.csv` in OpenSim's
/// storage format (tab-separated, header ending in `endheader`, `time`
/// first).
pub fn timeseries_sto(
    chain: &Chain,
    traj: &Trajectory,
    optimal_length: f64,
) -> Result<String, Error> {
    let mut cols = mass_columns(chain, traj, optimal_length);
    cols.names[0] = "time".into();
    let mut out = String::from("massmuscle_timeseries\nversion=1\n");
    out.push_str(&format!(
        "nRows={}\nnColumns={}\ninDegrees=no\n",
        cols.rows.len(),
        cols.names.len()
    ));
    out.push_str(&format!(
        "# {SIGN_CONVENTION}; column suffixes give units\nendheader\n"
    ));
    out.push_str(&cols.names.join("\t"));
    out.push('\n');
    for row in &cols.rows {
        let cells: Result<Vec<String>, Error> =
            row.iter().map(|x| finite(*x, "time series")).collect();
        out.push_str(&cells?.join("\t"));
        out.push('\n');
    }
    Ok(out)
}
