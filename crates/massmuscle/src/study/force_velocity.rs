//! The whole muscle's apparent force-velocity curve: simulation I over a
//! list of loads, the peak shortening rate of each against the massless
//! Hill rate, and a least-squares fit of Hill's equation to the massive
//! muscle's points (apparent `epsdot0` and curvature), so a user sees how
//! mass reshapes the relation.

use crate::config::{ProtocolKind, SimulationPlan};
use crate::error::{ConfigError, Error};
use crate::output::figures::{line_figure, LineCurve, LineFigure};
use crate::output::{write_atomic, SIGN_CONVENTION};
use crate::protocol::{simulate_in, Status};
use crate::solve::{Cancel, RunContext};
use serde::Serialize;
use std::path::Path;

/// The loads of the default curve, as fractions of the isometric force
/// `q F0` (the CLI multiplies them by the activation).
pub const DEFAULT_LOADS: [f64; 12] = [
    0.01, 0.025, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.75, 0.9,
];

/// One point of the curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CurvePoint {
    /// Load, `F / F0`.
    pub load: f64,
    /// Peak shortening rate of the massive muscle, 1/s (negative).
    pub peak_strain_rate: f64,
    /// The massless Hill rate at the same load and activation, 1/s.
    pub massless_strain_rate: f64,
    /// `peak_strain_rate / massless_strain_rate`.
    pub ratio: f64,
    /// How to read the peak.
    pub status: Status,
}

/// Hill's equation fitted to the massive muscle's points:
/// `F / (q F0) = (1 - r / e0) / (1 + r / (k e0))`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HillFit {
    /// Apparent maximum shortening rate `e0`, 1/s (negative).
    pub epsdot0: f64,
    /// Apparent curvature `k`.
    pub curvature: f64,
    /// Root-mean-square residual of the fitted rates, relative to `|e0|`.
    pub rms_residual: f64,
    /// The input fibre's values, for comparison.
    pub input_epsdot0: f64,
    /// See `input_epsdot0`.
    pub input_curvature: f64,
}

/// The curve and its fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ForceVelocityCurve {
    /// The points, in the order of the loads.
    pub points: Vec<CurvePoint>,
    /// The fit (over the points whose status is `ok`).
    pub fit: Option<HillFit>,
    /// The activation of the curve.
    pub activation: f64,
    /// The parallel element's force at L0, `Fp(0)` (F/F0): the fit's
    /// normalised force is `(load - Fp(0)) / q`.
    pub passive_at_l0: f64,
    /// Muscle mass, kg.
    pub mass_kg: f64,
}

/// The shortening rate Hill's equation gives at normalised force `f`.
fn hill_rate(f: f64, e0: f64, k: f64) -> f64 {
    e0 * k * (1.0 - f) / (k + f)
}

/// Least squares of the rates over `(f_i, r_i)` by Gauss-Newton with a
/// Levenberg damping, from `(e0, k)`; returns `(e0, k, rms / |e0|)`.
pub fn fit_hill(points: &[(f64, f64)], e0: f64, k: f64) -> Option<(f64, f64, f64)> {
    if points.len() < 3 {
        return None;
    }
    let residuals = |e0: f64, k: f64| -> f64 {
        points
            .iter()
            .map(|&(f, r)| (hill_rate(f, e0, k) - r).powi(2))
            .sum()
    };
    let (mut e0, mut k, mut lambda) = (e0, k, 1e-3);
    let mut cost = residuals(e0, k);
    for _ in 0..200 {
        // Normal equations of the 2-parameter problem (analytic partials).
        let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for &(f, r) in points {
            let res = hill_rate(f, e0, k) - r;
            let d_e0 = k * (1.0 - f) / (k + f);
            let d_k = e0 * (1.0 - f) * f / ((k + f) * (k + f));
            a11 += d_e0 * d_e0;
            a12 += d_e0 * d_k;
            a22 += d_k * d_k;
            b1 += d_e0 * res;
            b2 += d_k * res;
        }
        let (a11d, a22d) = (a11 * (1.0 + lambda), a22 * (1.0 + lambda));
        let det = a11d * a22d - a12 * a12;
        if det == 0.0 || !det.is_finite() {
            break;
        }
        let step_e0 = -(a22d * b1 - a12 * b2) / det;
        let step_k = -(a11d * b2 - a12 * b1) / det;
        let (e_new, k_new) = (e0 + step_e0, k + step_k);
        let new_cost = if k_new > 0.0 && e_new < 0.0 {
            residuals(e_new, k_new)
        } else {
            f64::INFINITY
        };
        if new_cost < cost {
            let converged = (step_e0 / e0).abs() < 1e-13 && (step_k / k).abs() < 1e-13;
            (e0, k, cost) = (e_new, k_new, new_cost);
            lambda = (lambda * 0.3).max(1e-12);
            if converged {
                break;
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e12 {
                break;
            }
        }
    }
    Some((e0, k, (cost / points.len() as f64).sqrt() / e0.abs()))
}

/// Runs simulation I of `plan`'s muscle at every load of `loads`, in
/// parallel on `jobs` threads (each run stops once `cancel` is set), and
/// fits Hill's equation to the result.
pub fn force_velocity_curve(
    plan: &SimulationPlan,
    loads: &[f64],
    jobs: Option<usize>,
    cancel: Option<&Cancel>,
) -> Result<ForceVelocityCurve, Error> {
    if plan.protocol != ProtocolKind::Isotonic || plan.length_control.is_some() {
        return Err(ConfigError::new(
            "protocol",
            plan.protocol,
            "isotonic (the curve runs simulation I at each load)",
        )
        .into());
    }
    if plan.muscle.drive.is_some() {
        return Err(ConfigError::new(
            "excitation",
            "not constant",
            "constant (the curve is taken at a constant activation)",
        )
        .into());
    }
    for &load in loads {
        if !(load.is_finite() && load > 0.0 && load < 1.0) {
            return Err(ConfigError::new("loads", load, "loads in (0, 1) F0").into());
        }
    }
    // A repeated load is one point of the curve counted twice in the fit.
    if let Some(w) = loads
        .iter()
        .enumerate()
        .find_map(|(i, a)| loads[..i].contains(a).then_some(*a))
    {
        return Err(
            ConfigError::new("loads", w, "distinct loads (this one is given twice)").into(),
        );
    }
    let jobs = crate::study::limits::jobs(jobs)?;
    // The caller's cancel flag reaches the worker threads.
    let ctx = RunContext {
        cancel: cancel.cloned(),
        ..Default::default()
    };
    let run = |&load: &f64| -> Result<CurvePoint, Error> {
        let mut p = plan.clone();
        p.muscle.load = load;
        p.energy = false;
        let o = simulate_in(&p, &ctx)?;
        let m = o.shortening().expect("simulation I");
        Ok(CurvePoint {
            load,
            peak_strain_rate: m.max_strain_rate,
            massless_strain_rate: m.massless_strain_rate.unwrap_or(f64::NAN),
            ratio: m.massless_ratio.unwrap_or(f64::NAN),
            status: m.status,
        })
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| Error::Other(format!("cannot start worker threads: {e}")))?;
    let points: Vec<CurvePoint> = pool.install(|| {
        use rayon::prelude::*;
        loads.par_iter().map(run).collect::<Result<Vec<_>, Error>>()
    })?;
    let q = plan.muscle.activation;
    let fibre = &plan.muscle.fibre;
    // At L0 (Fa = 1) the contractile element carries the load less the
    // parallel element's share.
    let passive = plan.muscle.passive_curve.value(0.0);
    let data: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| p.status == Status::Ok && p.massless_strain_rate.is_finite())
        .map(|p| ((p.load - passive) / q, p.peak_strain_rate))
        .collect();
    let fit = fit_hill(&data, fibre.epsdot0, fibre.curvature).map(|(e0, k, rms)| HillFit {
        epsdot0: e0,
        curvature: k,
        rms_residual: rms,
        input_epsdot0: fibre.epsdot0,
        input_curvature: fibre.curvature,
    });
    Ok(ForceVelocityCurve {
        points,
        fit,
        activation: q,
        passive_at_l0: passive,
        mass_kg: plan.muscle.mass(),
    })
}

/// Writes `force_velocity.csv`, `force_velocity.json` (points and fit)
/// and `force_velocity.svg/.png` into `dir`.
pub fn write_force_velocity(dir: &Path, curve: &ForceVelocityCurve) -> Result<(), Error> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut csv = format!(
        "# massmuscle {}: whole-muscle force-velocity curve (simulation I at each load); units: load F/F0; \
         rates 1/s; ratio 1; activation {}; mass {} kg; {SIGN_CONVENTION}\n\
         load,peak_strain_rate,massless_strain_rate,ratio,status\n",
        crate::VERSION,
        curve.activation,
        curve.mass_kg
    );
    for p in &curve.points {
        csv.push_str(&format!(
            "{},{},{},{},{}\n",
            p.load, p.peak_strain_rate, p.massless_strain_rate, p.ratio, p.status
        ));
    }
    write_atomic(&dir.join("force_velocity.csv"), csv.as_bytes())?;
    let json = serde_json::to_string_pretty(curve).map_err(|e| Error::Other(e.to_string()))?;
    write_atomic(&dir.join("force_velocity.json"), json.as_bytes())?;
    let massive = LineCurve {
        label: "massive muscle (peak rate)".into(),
        points: curve
            .points
            .iter()
            .map(|p| (-p.peak_strain_rate, p.load))
            .collect(),
        dashed: false,
        arrows: false,
    };
    let massless = LineCurve {
        label: "massless Hill curve".into(),
        points: curve
            .points
            .iter()
            .filter(|p| p.massless_strain_rate.is_finite())
            .map(|p| (-p.massless_strain_rate, p.load))
            .collect(),
        dashed: true,
        arrows: false,
    };
    let mut curves = vec![massive, massless];
    if let Some(fit) = &curve.fit {
        let q = curve.activation;
        curves.push(LineCurve {
            label: format!(
                "Hill fit: epsdot0 {:.4} 1/s, k {:.4} (rms {:.1e})",
                fit.epsdot0, fit.curvature, fit.rms_residual
            ),
            points: (0..=50)
                .map(|j| {
                    let f = j as f64 / 50.0;
                    (
                        -hill_rate(f, fit.epsdot0, fit.curvature),
                        f * q + curve.passive_at_l0,
                    )
                })
                .collect(),
            dashed: false,
            arrows: false,
        });
    }
    let fig = LineFigure {
        title: format!(
            "Force-velocity: {:.4} kg, activation {}",
            curve.mass_kg, curve.activation
        ),
        x_desc: "shortening rate -epsdot (1/s)".into(),
        y_desc: "load F / F0".into(),
        curves,
    };
    line_figure(dir, "force_velocity", &fig)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fit_recovers_a_hill_curve_from_its_own_points() {
        let (e0, k) = (-7.3, 0.21);
        let pts: Vec<(f64, f64)> = DEFAULT_LOADS
            .iter()
            .map(|&f| (f, hill_rate(f, e0, k)))
            .collect();
        let (fe, fk, rms) = fit_hill(&pts, -10.0, 0.29).unwrap();
        assert!(
            (fe / e0 - 1.0).abs() < 1e-9 && (fk / k - 1.0).abs() < 1e-9,
            "{fe} {fk}"
        );
        assert!(rms < 1e-9);
        // Hill's equation itself: Fv(hill_rate(f)) = f.
        let fv = crate::model::ForceVelocity::new(e0, k);
        for &f in &DEFAULT_LOADS {
            assert!((fv.value(hill_rate(f, e0, k)) - f).abs() < 1e-12);
        }
    }
}
