//! Millard, Uchida, Seth and Delp 2013 (J. Biomech. Eng. 135:021005), the
//! curves of OpenSim 4.6's `Millard2012EquilibriumMuscle`: each a chain of
//! quintic Bezier "corner" segments built from a handful of parameters
//! exactly as OpenSim's `SmoothSegmentedFunctionFactory` places them, with
//! linear extrapolation outside the first and last control points.
//!
//! A corner segment joins `(x0, y0)` (slope `dydx0`) to `(x1, y1)` (slope
//! `dydx1`): with `(xC, yC)` the intersection of the two tangent lines and
//! the curviness `c = 0.1 + 0.8 curviness`, its six control points are
//! `P0 = (x0, y0)`, `P1 = P2 = P0 + c (C - P0)`, `P3 = P4 = P5 + c (C - P5)`,
//! `P5 = (x1, y1)`. The doubled inner points give zero second derivative
//! `d2y/dx2` at both ends, so joined segments are C2.
//!
//! Evaluation solves `x(u) = x` for the Bezier parameter `u` by safeguarded
//! Newton iteration to machine precision (OpenSim stops at a residual of
//! `100 eps`, which bounds how closely it can be matched; docs/opensim.md);
//! `dy/dx = y'(u) / x'(u)`. The integral is exact: `y(u) x'(u)` is a
//! polynomial of degree 9, integrated by 5-point Gauss-Legendre quadrature
//! in `u` (OpenSim integrates numerically and splines the result).

use super::{OpenSimCurve, Params};
use crate::error::ConfigError;

/// One quintic Bezier segment: control points `x[k]`, `y[k]`, k = 0..5.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuinticBezier {
    /// Abscissae of the control points (non-decreasing for a corner).
    pub x: [f64; 6],
    /// Ordinates of the control points.
    pub y: [f64; 6],
}

/// Binomial coefficients C(5, k).
const BINOM5: [f64; 6] = [1.0, 5.0, 10.0, 10.0, 5.0, 1.0];

/// `sum_k C(5,k) (1-u)^(5-k) u^k p[k]`.
fn bernstein(p: &[f64; 6], u: f64) -> f64 {
    let s = 1.0 - u;
    let mut upow = [1.0; 6];
    let mut spow = [1.0; 6];
    for k in 1..6 {
        upow[k] = upow[k - 1] * u;
        spow[k] = spow[k - 1] * s;
    }
    (0..6)
        .map(|k| BINOM5[k] * spow[5 - k] * upow[k] * p[k])
        .sum()
}

/// `d/du` of [`bernstein`]: `5 sum_k C(4,k) (1-u)^(4-k) u^k (p[k+1] - p[k])`.
fn bernstein_du(p: &[f64; 6], u: f64) -> f64 {
    const BINOM4: [f64; 5] = [1.0, 4.0, 6.0, 4.0, 1.0];
    let s = 1.0 - u;
    let mut upow = [1.0; 5];
    let mut spow = [1.0; 5];
    for k in 1..5 {
        upow[k] = upow[k - 1] * u;
        spow[k] = spow[k - 1] * s;
    }
    5.0 * (0..5)
        .map(|k| BINOM4[k] * spow[4 - k] * upow[k] * (p[k + 1] - p[k]))
        .sum::<f64>()
}

/// 5-point Gauss-Legendre nodes and weights on [-1, 1] (exact for degree 9).
const GAUSS5: [(f64, f64); 5] = [
    (0.0, 0.568_888_888_888_888_9),
    (-0.538_469_310_105_683_1, 0.478_628_670_499_366_47),
    (0.538_469_310_105_683_1, 0.478_628_670_499_366_47),
    (-0.906_179_845_938_664, 0.236_926_885_056_189_08),
    (0.906_179_845_938_664, 0.236_926_885_056_189_08),
];

impl QuinticBezier {
    /// The corner segment from `(x0, y0)` with slope `dydx0` to `(x1, y1)`
    /// with slope `dydx1`, `c` the scaled curviness in [0.1, 0.9]. Fails
    /// (with the reason) when the tangent lines do not form a C-shaped
    /// corner: the intersection must lie closer to each end than the ends
    /// are to each other.
    pub fn corner(
        x0: f64,
        y0: f64,
        dydx0: f64,
        x1: f64,
        y1: f64,
        dydx1: f64,
        c: f64,
    ) -> Result<Self, String> {
        let xc = if (dydx0 - dydx1).abs() > f64::EPSILON.sqrt() {
            (y1 - y0 - x1 * dydx1 + x0 * dydx0) / (dydx0 - dydx1)
        } else {
            0.5 * (x1 + x0)
        };
        let yc = (xc - x1) * dydx1 + y1;
        let d2 = |ax: f64, ay: f64, bx: f64, by: f64| (ax - bx) * (ax - bx) + (ay - by) * (ay - by);
        let (a, b, ends) = (d2(xc, yc, x0, y0), d2(xc, yc, x1, y1), d2(x0, y0, x1, y1));
        if !(ends > a && ends > b) {
            return Err(format!(
                "the tangents at ({x0}, {y0}) slope {dydx0} and ({x1}, {y1}) slope {dydx1} do not form a C-shaped corner"
            ));
        }
        let (x0m, y0m) = (x0 + c * (xc - x0), y0 + c * (yc - y0));
        let (x1m, y1m) = (x1 + c * (xc - x1), y1 + c * (yc - y1));
        Ok(Self {
            x: [x0, x0m, x0m, x1m, x1m, x1],
            y: [y0, y0m, y0m, y1m, y1m, y1],
        })
    }

    /// The parameter `u` in [0, 1] with `x(u) = x`, for `x` within the
    /// segment (x(u) is increasing): Newton steps kept inside a shrinking
    /// bracket, to the last bit.
    pub fn solve_u(&self, x: f64) -> f64 {
        let (mut lo, mut hi) = (0.0, 1.0);
        let span = self.x[5] - self.x[0];
        let mut u = ((x - self.x[0]) / span).clamp(0.0, 1.0);
        for _ in 0..100 {
            let f = bernstein(&self.x, u) - x;
            if f == 0.0 {
                return u;
            }
            if f < 0.0 {
                lo = u;
            } else {
                hi = u;
            }
            let d = bernstein_du(&self.x, u);
            let mut next = u - f / d;
            if !(next > lo && next < hi) {
                next = 0.5 * (lo + hi);
            }
            if next == u || hi - lo <= f64::EPSILON * 0.5 {
                return next;
            }
            u = next;
        }
        u
    }

    /// `(y, dy/dx)` at parameter `u`.
    pub fn at(&self, u: f64) -> (f64, f64) {
        (
            bernstein(&self.y, u),
            bernstein_du(&self.y, u) / bernstein_du(&self.x, u),
        )
    }

    /// `integral of y dx` from the segment's start to parameter `u` (exact).
    pub fn integral_to(&self, u: f64) -> f64 {
        let half = 0.5 * u;
        GAUSS5
            .iter()
            .map(|(t, w)| {
                let s = half * (1.0 + t);
                w * bernstein(&self.y, s) * bernstein_du(&self.x, s)
            })
            .sum::<f64>()
            * half
    }
}

/// A chain of quintic Bezier segments with linear extrapolation: OpenSim's
/// `SmoothSegmentedFunction`.
#[derive(Debug, Clone, PartialEq)]
pub struct SmoothSegmented {
    segments: Vec<QuinticBezier>,
    /// Values and slopes at the two ends (used beyond them).
    ends: [(f64, f64); 2],
    /// The integral from the first point to the start of each segment, and
    /// to the last point (`segments.len() + 1` entries).
    cumulative: Vec<f64>,
}

impl SmoothSegmented {
    /// A curve through `segments` (each starting where the last ends).
    pub fn new(segments: Vec<QuinticBezier>, ends: [(f64, f64); 2]) -> Self {
        let mut cumulative = vec![0.0];
        for s in &segments {
            let last = *cumulative.last().expect("starts with 0");
            cumulative.push(last + s.integral_to(1.0));
        }
        Self {
            segments,
            ends,
            cumulative,
        }
    }

    /// The segments.
    pub fn segments(&self) -> &[QuinticBezier] {
        &self.segments
    }

    /// The segment holding `x` (x within the domain): the first with
    /// `x0 <= x < x5`, or the last for its end point, as OpenSim picks.
    fn segment_of(&self, x: f64) -> usize {
        self.segments
            .iter()
            .position(|s| x >= s.x[0] && x < s.x[5])
            .unwrap_or(self.segments.len() - 1)
    }
}

impl OpenSimCurve for SmoothSegmented {
    fn eval(&self, x: f64) -> (f64, f64) {
        let (lo, hi) = self.domain();
        if x < lo {
            let (y0, k0) = self.ends[0];
            return (y0 + k0 * (x - lo), k0);
        }
        if x > hi {
            let (y1, k1) = self.ends[1];
            return (y1 + k1 * (x - hi), k1);
        }
        let s = &self.segments[self.segment_of(x)];
        s.at(s.solve_u(x))
    }

    /// From the first control point (OpenSim's reference for the passive
    /// and tendon curves), quadratic beyond the ends.
    fn integral(&self, x: f64) -> Option<f64> {
        let (lo, hi) = self.domain();
        Some(if x < lo {
            let (y0, k0) = self.ends[0];
            let d = x - lo;
            y0 * d + 0.5 * k0 * d * d
        } else if x > hi {
            let (y1, k1) = self.ends[1];
            let d = x - hi;
            self.cumulative[self.segments.len()] + y1 * d + 0.5 * k1 * d * d
        } else {
            let i = self.segment_of(x);
            let s = &self.segments[i];
            self.cumulative[i] + s.integral_to(s.solve_u(x))
        })
    }

    fn domain(&self) -> (f64, f64) {
        (
            self.segments[0].x[0],
            self.segments[self.segments.len() - 1].x[5],
        )
    }
}

/// OpenSim's map of a user curviness in [0, 1] to the corner fraction.
fn scale_curviness(c: f64) -> f64 {
    0.1 + 0.8 * c
}

/// Builds corners through `points` `(x, y, dydx)` with scaled curviness
/// per segment, naming `curve` in an error.
fn corners(
    curve: &str,
    points: &[(f64, f64, f64)],
    c: &[f64],
) -> Result<Vec<QuinticBezier>, ConfigError> {
    points
        .windows(2)
        .zip(c)
        .map(|(w, &c)| {
            let ((x0, y0, k0), (x1, y1, k1)) = (w[0], w[1]);
            QuinticBezier::corner(x0, y0, k0, x1, y1, k1, c).map_err(|why| {
                ConfigError::new(
                    curve,
                    "these parameters",
                    format!("parameters whose corners are C-shaped ({why})"),
                )
            })
        })
        .collect()
}

fn check(
    field: &str,
    value: f64,
    ok: bool,
    allowed: impl Into<String>,
) -> Result<f64, ConfigError> {
    if ok {
        Ok(value)
    } else {
        Err(ConfigError::new(field, value, allowed))
    }
}

fn check_curviness(field: &str, value: f64) -> Result<f64, ConfigError> {
    check(field, value, (0.0..=1.0).contains(&value), "[0, 1]")
}

/// OpenSim's `ActiveForceLengthCurve`: five corners through the ascending
/// limb, the shallow plateau, the peak (1, 1) and the descending limb, at
/// `minimum_value` outside `[min, max]_norm_active_fiber_length`.
/// Properties (defaults): `min_norm_active_fiber_length` (0.4441),
/// `transition_norm_fiber_length` (0.73), `max_norm_active_fiber_length`
/// (1.8123), `shallow_ascending_slope` (0.8616), `minimum_value` (0.1);
/// curviness 1 and the peak at 1 as OpenSim fixes them.
pub fn active_force_length(p: &mut Params) -> Result<SmoothSegmented, ConfigError> {
    let x0 = p.get("min_norm_active_fiber_length", 0.47 - 0.0259)?;
    let x1 = p.get("transition_norm_fiber_length", 0.73)?;
    let x3 = p.get("max_norm_active_fiber_length", 1.8123)?;
    let dydx = p.get("shallow_ascending_slope", 0.8616)?;
    let ylow = p.get("minimum_value", 0.1)?;
    let x2 = 1.0;
    let root_eps = f64::EPSILON.sqrt();
    check(
        "min_norm_active_fiber_length",
        x0,
        x0 >= 0.0,
        "[0, transition_norm_fiber_length)",
    )?;
    check(
        "transition_norm_fiber_length",
        x1,
        x1 > x0 + root_eps && x2 > x1 + root_eps,
        "(min_norm_active_fiber_length, 1)",
    )?;
    check(
        "max_norm_active_fiber_length",
        x3,
        x3 > x2 + root_eps,
        "(1, inf)",
    )?;
    check("minimum_value", ylow, ylow >= 0.0, "[0, inf)")?;
    let upper = (1.0 - ylow) / (x2 - x1);
    check(
        "shallow_ascending_slope",
        dydx,
        dydx >= 0.0 && dydx < upper,
        format!("[0, {upper}) = [0, (1 - minimum_value) / (1 - transition_norm_fiber_length))"),
    )?;
    let c = scale_curviness(1.0);
    let x_delta = 0.05 * x2;
    let xs = x2 - x_delta;
    let y1 = 1.0 - dydx * (xs - x1);
    let dydx01 = 1.25 * y1 / (x1 - x0);
    let x01 = x0 + 0.5 * (x1 - x0);
    let y01 = 0.5 * y1;
    let x1s = x1 + 0.5 * (xs - x1);
    let y1s = y1 + 0.5 * (1.0 - y1);
    let x23 = (x2 + x_delta) + 0.5 * (x3 - (x2 + x_delta));
    let y23 = 0.5;
    let dydx23 = -1.0 / ((x3 - x_delta) - (x2 + x_delta));
    let points = [
        (x0, ylow, 0.0),
        (x01, y01, dydx01),
        (x1s, y1s, dydx),
        (x2, 1.0, 0.0),
        (x23, y23, dydx23),
        (x3, ylow, 0.0),
    ];
    let segs = corners("active force-length curve", &points, &[c; 5])?;
    Ok(SmoothSegmented::new(segs, [(ylow, 0.0), (ylow, 0.0)]))
}

/// OpenSim's `ForceVelocityCurve` on normalised velocity [-1, 1]: corners
/// from (-1, 0) through a point near -1, the isometric (0, 1), a point
/// near 1, to (1, fmaxE). Properties (defaults):
/// `concentric_slope_at_vmax` (0), `concentric_slope_near_vmax` (0.25),
/// `isometric_slope` (5), `eccentric_slope_at_vmax` (0),
/// `eccentric_slope_near_vmax` (0.15),
/// `max_eccentric_velocity_force_multiplier` (1.4),
/// `concentric_curviness` (0.6), `eccentric_curviness` (0.9).
pub fn force_velocity(p: &mut Params) -> Result<SmoothSegmented, ConfigError> {
    let dydx_c = p.get("concentric_slope_at_vmax", 0.0)?;
    let dydx_near_c = p.get("concentric_slope_near_vmax", 0.25)?;
    let dydx_iso = p.get("isometric_slope", 5.0)?;
    let dydx_e = p.get("eccentric_slope_at_vmax", 0.0)?;
    let dydx_near_e = p.get("eccentric_slope_near_vmax", 0.15)?;
    let fmax_e = p.get("max_eccentric_velocity_force_multiplier", 1.4)?;
    let conc = p.get("concentric_curviness", 0.6)?;
    let ecc = p.get("eccentric_curviness", 0.9)?;
    check(
        "max_eccentric_velocity_force_multiplier",
        fmax_e,
        fmax_e > 1.0,
        "(1, inf)",
    )?;
    check(
        "concentric_slope_at_vmax",
        dydx_c,
        (0.0..1.0).contains(&dydx_c),
        "[0, 1)",
    )?;
    check(
        "concentric_slope_near_vmax",
        dydx_near_c,
        dydx_near_c > dydx_c && dydx_near_c <= 1.0,
        "(concentric_slope_at_vmax, 1]",
    )?;
    check("isometric_slope", dydx_iso, dydx_iso > 1.0, "(1, inf)")?;
    let top = fmax_e - 1.0;
    check(
        "eccentric_slope_at_vmax",
        dydx_e,
        dydx_e >= 0.0 && dydx_e < top,
        format!("[0, {top}) = [0, max_eccentric_velocity_force_multiplier - 1)"),
    )?;
    check(
        "eccentric_slope_near_vmax",
        dydx_near_e,
        dydx_near_e >= dydx_e && dydx_near_e < top,
        format!("[eccentric_slope_at_vmax, {top})"),
    )?;
    let c_c = scale_curviness(check_curviness("concentric_curviness", conc)?);
    let c_e = scale_curviness(check_curviness("eccentric_curviness", ecc)?);
    let (x_c, y_c) = (-1.0, 0.0);
    let x_near_c = -0.9;
    let y_near_c = y_c + 0.5 * dydx_near_c * (x_near_c - x_c) + 0.5 * dydx_c * (x_near_c - x_c);
    let (x_e, y_e) = (1.0, fmax_e);
    let x_near_e = 0.9;
    let y_near_e = y_e + 0.5 * dydx_near_e * (x_near_e - x_e) + 0.5 * dydx_e * (x_near_e - x_e);
    let points = [
        (x_c, y_c, dydx_c),
        (x_near_c, y_near_c, dydx_near_c),
        (0.0, 1.0, dydx_iso),
        (x_near_e, y_near_e, dydx_near_e),
        (x_e, y_e, dydx_e),
    ];
    let segs = corners("force-velocity curve", &points, &[c_c, c_c, c_e, c_e])?;
    Ok(SmoothSegmented::new(segs, [(y_c, dydx_c), (y_e, dydx_e)]))
}

/// OpenSim's `FiberForceLengthCurve` (the passive curve): zero up to `1 +
/// strain_at_zero_force`, a foot of slope `stiffness_at_low_force`, then
/// up to 1 at `1 + strain_at_one_norm_force` with slope
/// `stiffness_at_one_norm_force`, linear beyond. Properties (defaults):
/// `strain_at_zero_force` (0), `strain_at_one_norm_force` (0.7), and the
/// optional three `stiffness_at_low_force`, `stiffness_at_one_norm_force`,
/// `curviness`: all given or none (then 0.2, 2 / (e1 - e0), 0.75, as
/// OpenSim fits them).
pub fn fiber_force_length(p: &mut Params) -> Result<SmoothSegmented, ConfigError> {
    let e_zero = p.get("strain_at_zero_force", 0.0)?;
    let e_iso = p.get("strain_at_one_norm_force", 0.7)?;
    let k_low = p.get_opt("stiffness_at_low_force")?;
    let k_iso = p.get_opt("stiffness_at_one_norm_force")?;
    let curv = p.get_opt("curviness")?;
    let (k_low, k_iso, curv) = match (k_low, k_iso, curv) {
        (Some(a), Some(b), Some(c)) => (a, b, c),
        (None, None, None) => (0.2, 2.0 / (e_iso - e_zero), 0.75),
        _ => {
            return Err(ConfigError::new(
                "stiffness_at_low_force, stiffness_at_one_norm_force, curviness",
                "some given",
                "all three given or none",
            ))
        }
    };
    check(
        "strain_at_one_norm_force",
        e_iso,
        e_iso > e_zero,
        "(strain_at_zero_force, inf)",
    )?;
    let span = e_iso - e_zero;
    check(
        "stiffness_at_one_norm_force",
        k_iso,
        k_iso > 1.0 / span,
        format!(
            "({}, inf) = (1 / (strain_at_one_norm_force - strain_at_zero_force), inf)",
            1.0 / span
        ),
    )?;
    check(
        "stiffness_at_low_force",
        k_low,
        k_low > 0.0 && k_low < 1.0 / span,
        format!("(0, {})", 1.0 / span),
    )?;
    let c = scale_curviness(check_curviness("curviness", curv)?);
    let x_zero = 1.0 + e_zero;
    let x_iso = 1.0 + e_iso;
    let delta_x = (0.1 / k_iso).min(0.1 * (x_iso - x_zero));
    let x_low = x_zero + delta_x;
    let x_foot = x_zero + 0.5 * (x_low - x_zero);
    let y_low = k_low * (x_low - x_foot);
    let points = [
        (x_zero, 0.0, 0.0),
        (x_low, y_low, k_low),
        (x_iso, 1.0, k_iso),
    ];
    let segs = corners("fiber force-length curve", &points, &[c; 2])?;
    Ok(SmoothSegmented::new(segs, [(0.0, 0.0), (1.0, k_iso)]))
}

/// OpenSim's `TendonForceLengthCurve`: zero up to slack length 1, a toe to
/// `norm_force_at_toe_end`, then linear with slope
/// `stiffness_at_one_norm_force` (1 at `1 + strain_at_one_norm_force`).
/// Properties (defaults): `strain_at_one_norm_force` (0.049) and the
/// optional three `stiffness_at_one_norm_force`, `norm_force_at_toe_end`,
/// `curviness`: all given or none (then 1.375 / e0, 2/3, 0.5).
pub fn tendon_force_length(p: &mut Params) -> Result<SmoothSegmented, ConfigError> {
    let e_iso = p.get("strain_at_one_norm_force", 0.049)?;
    let k_iso = p.get_opt("stiffness_at_one_norm_force")?;
    let f_toe = p.get_opt("norm_force_at_toe_end")?;
    let curv = p.get_opt("curviness")?;
    check("strain_at_one_norm_force", e_iso, e_iso > 0.0, "(0, inf)")?;
    let (k_iso, f_toe, curv) = match (k_iso, f_toe, curv) {
        (Some(a), Some(b), Some(c)) => (a, b, c),
        (None, None, None) => (1.375 / e_iso, 2.0 / 3.0, 0.5),
        _ => {
            return Err(ConfigError::new(
                "stiffness_at_one_norm_force, norm_force_at_toe_end, curviness",
                "some given",
                "all three given or none",
            ))
        }
    };
    check(
        "norm_force_at_toe_end",
        f_toe,
        f_toe > 0.0 && f_toe < 1.0,
        "(0, 1)",
    )?;
    check(
        "stiffness_at_one_norm_force",
        k_iso,
        k_iso > 1.0 / e_iso,
        format!(
            "({}, inf) = (1 / strain_at_one_norm_force, inf)",
            1.0 / e_iso
        ),
    )?;
    let c = scale_curviness(check_curviness("curviness", curv)?);
    let x_iso = 1.0 + e_iso;
    let x_toe = (f_toe - 1.0) / k_iso + x_iso;
    let x_foot = 1.0 + (x_toe - 1.0) / 10.0;
    let y_toe_mid = 0.5 * f_toe;
    let x_toe_mid = (y_toe_mid - 1.0) / k_iso + x_iso;
    let dydx_toe_mid = y_toe_mid / (x_toe_mid - x_foot);
    let x_toe_ctrl = x_foot + 0.5 * (x_toe_mid - x_foot);
    let y_toe_ctrl = dydx_toe_mid * (x_toe_ctrl - x_foot);
    let points = [
        (1.0, 0.0, 0.0),
        (x_toe_ctrl, y_toe_ctrl, dydx_toe_mid),
        (x_toe, f_toe, k_iso),
    ];
    let segs = corners("tendon force-length curve", &points, &[c; 2])?;
    Ok(SmoothSegmented::new(segs, [(0.0, 0.0), (f_toe, k_iso)]))
}

#[cfg(test)]
mod tests {
    use super::super::testing::{check_integral, check_slope, rel};
    use super::*;
    use std::collections::BTreeMap;

    fn params(list: &[(&str, f64)]) -> Params {
        Params::new(
            list.iter()
                .map(|(k, v)| (k.to_string(), *v))
                .collect::<BTreeMap<_, _>>(),
        )
    }

    /// Default and non-default parameter sets of each curve.
    fn all_curves() -> Vec<(&'static str, SmoothSegmented)> {
        vec![
            (
                "afl default",
                active_force_length(&mut params(&[])).unwrap(),
            ),
            (
                "afl custom",
                active_force_length(&mut params(&[
                    ("min_norm_active_fiber_length", 0.5),
                    ("transition_norm_fiber_length", 0.8),
                    ("max_norm_active_fiber_length", 1.6),
                    ("shallow_ascending_slope", 0.5),
                    ("minimum_value", 0.05),
                ]))
                .unwrap(),
            ),
            ("fv default", force_velocity(&mut params(&[])).unwrap()),
            (
                "fv custom",
                force_velocity(&mut params(&[
                    ("concentric_slope_at_vmax", 0.1),
                    ("concentric_slope_near_vmax", 0.3),
                    ("isometric_slope", 4.0),
                    ("eccentric_slope_at_vmax", 0.05),
                    ("eccentric_slope_near_vmax", 0.2),
                    ("max_eccentric_velocity_force_multiplier", 1.6),
                    ("concentric_curviness", 0.3),
                    ("eccentric_curviness", 0.7),
                ]))
                .unwrap(),
            ),
            ("ffl default", fiber_force_length(&mut params(&[])).unwrap()),
            (
                "ffl custom",
                fiber_force_length(&mut params(&[
                    ("strain_at_zero_force", -0.1),
                    ("strain_at_one_norm_force", 0.5),
                    ("stiffness_at_low_force", 0.5),
                    ("stiffness_at_one_norm_force", 5.0),
                    ("curviness", 0.3),
                ]))
                .unwrap(),
            ),
            (
                "tfl default",
                tendon_force_length(&mut params(&[])).unwrap(),
            ),
            (
                "tfl custom",
                tendon_force_length(&mut params(&[
                    ("strain_at_one_norm_force", 0.06),
                    ("stiffness_at_one_norm_force", 30.0),
                    ("norm_force_at_toe_end", 0.5),
                    ("curviness", 0.8),
                ]))
                .unwrap(),
            ),
        ]
    }

    /// Second `u`-derivative: `20 sum_k C(3,k) (1-u)^(3-k) u^k (p[k+2] - 2 p[k+1] + p[k])`.
    fn bernstein_du2(p: &[f64; 6], u: f64) -> f64 {
        const BINOM3: [f64; 4] = [1.0, 3.0, 3.0, 1.0];
        let s = 1.0 - u;
        20.0 * (0..4)
            .map(|k| {
                BINOM3[k]
                    * s.powi(3 - k as i32)
                    * u.powi(k as i32)
                    * (p[k + 2] - 2.0 * p[k + 1] + p[k])
            })
            .sum::<f64>()
    }

    #[test]
    fn bernstein_matches_its_derivative_and_endpoints() {
        let p = [0.3, -1.0, 2.0, 0.5, 4.0, -2.0];
        assert_eq!(bernstein(&p, 0.0), 0.3);
        assert_eq!(bernstein(&p, 1.0), -2.0);
        // Bezier end tangents: 5 (p1 - p0), 5 (p5 - p4).
        assert!(rel(bernstein_du(&p, 0.0), 5.0 * (-1.3), 1.0) < 1e-15);
        assert!(rel(bernstein_du(&p, 1.0), 5.0 * (-6.0), 1.0) < 1e-15);
        for i in 1..100 {
            let u = i as f64 / 100.0;
            let h = 1e-6;
            let fd = (bernstein(&p, u + h) - bernstein(&p, u - h)) / (2.0 * h);
            assert!(rel(bernstein_du(&p, u), fd, 1.0) < 1e-8);
            let fd2 = (bernstein_du(&p, u + h) - bernstein_du(&p, u - h)) / (2.0 * h);
            assert!(rel(bernstein_du2(&p, u), fd2, 1.0) < 1e-8);
        }
        // Partition of unity: a constant polygon is that constant.
        assert!((bernstein(&[2.5; 6], 0.37) - 2.5).abs() < 1e-15);
    }

    #[test]
    fn corners_pass_through_their_ends_with_their_slopes() {
        let s = QuinticBezier::corner(0.0, 0.0, 0.0, 1.0, 1.0, 3.0, 0.5).unwrap();
        assert_eq!(s.at(0.0), (0.0, 0.0));
        let (y1, k1) = s.at(1.0);
        assert_eq!(y1, 1.0);
        assert!(rel(k1, 3.0, 1.0) < 1e-14);
        // An S-shaped request is refused.
        assert!(QuinticBezier::corner(0.0, 0.0, 10.0, 1.0, 1.0, 10.0, 0.5).is_err());
    }

    #[test]
    fn solve_u_inverts_x_to_the_last_bits() {
        for (name, c) in all_curves() {
            for s in c.segments() {
                for i in 0..=200 {
                    let u = i as f64 / 200.0;
                    let x = bernstein(&s.x, u);
                    let u2 = s.solve_u(x);
                    assert!(
                        (bernstein(&s.x, u2) - x).abs() <= 4.0 * f64::EPSILON * x.abs().max(1.0),
                        "{name} u {u}"
                    );
                }
            }
        }
    }

    #[test]
    fn joints_are_continuous_to_second_order() {
        for (name, c) in all_curves() {
            for w in c.segments().windows(2) {
                let (a, b) = (w[0], w[1]);
                assert_eq!(a.x[5], b.x[0], "{name}");
                let (ya, ka) = a.at(1.0);
                let (yb, kb) = b.at(0.0);
                assert!(rel(ya, yb, 1.0) < 1e-15, "{name} value at joint");
                assert!(rel(ka, kb, 1.0) < 1e-12, "{name} slope at joint {ka} {kb}");
                // The doubled inner control points zero d2y/dx2 at each end.
                for (seg, u) in [(a, 1.0), (b, 0.0)] {
                    let (x1, x2) = (bernstein_du(&seg.x, u), bernstein_du2(&seg.x, u));
                    let (y1, y2) = (bernstein_du(&seg.y, u), bernstein_du2(&seg.y, u));
                    let curvature = (y2 * x1 - y1 * x2) / (x1 * x1 * x1);
                    let scale = (y2.abs() * x1.abs() + y1.abs() * x2.abs()) / x1.abs().powi(3);
                    assert!(
                        curvature.abs() <= 1e-13 * scale,
                        "{name}: d2y/dx2 {curvature} at a joint"
                    );
                }
            }
            // And the ends meet the linear extrapolation.
            let (lo, hi) = c.domain();
            for (x, side) in [(lo, -1.0), (hi, 1.0)] {
                let (y, k) = c.eval(x);
                let (ye, ke) = c.eval(x + side * 1e-9);
                assert!(
                    (y + side * 1e-9 * k - ye).abs() < 1e-14 && rel(k, ke, 1.0) < 1e-12,
                    "{name} end {x}"
                );
            }
        }
    }

    #[test]
    fn slopes_match_central_differences() {
        for (name, c) in all_curves() {
            let (lo, hi) = c.domain();
            let pad = 0.1 * (hi - lo);
            // Kinks: none inside (C2); at the ends the slope is continuous.
            check_slope(&c, lo - pad, hi + pad, 1000, 1e-7 * (hi - lo), 1e-6, &[]);
            let _ = name;
        }
    }

    #[test]
    fn integrals_match_quadrature() {
        for (name, c) in all_curves() {
            if name.starts_with("ffl") || name.starts_with("tfl") {
                let (lo, hi) = c.domain();
                // Segment by segment (the joints are only C2, which would
                // limit the quadrature), then across all of them.
                for seg in c.segments() {
                    check_integral(&c, seg.x[0], seg.x[5], 1e-12);
                }
                check_integral(&c, hi, hi + 0.3 * (hi - lo), 1e-12);
                assert_eq!(c.integral(lo - 0.1), Some(0.0), "{name}");
            }
        }
    }

    #[test]
    fn default_curves_have_opensims_anchor_points() {
        let afl = active_force_length(&mut params(&[])).unwrap();
        assert_eq!(afl.eval(1.0), (1.0, 0.0));
        assert_eq!(afl.eval(0.2).0, 0.1);
        assert_eq!(afl.eval(2.0).0, 0.1);
        let fv = force_velocity(&mut params(&[])).unwrap();
        assert_eq!(fv.eval(0.0).0, 1.0);
        assert!(rel(fv.eval(0.0).1, 5.0, 1.0) < 1e-14);
        assert_eq!(fv.eval(-1.0).0, 0.0);
        assert_eq!(fv.eval(1.0).0, 1.4);
        let ffl = fiber_force_length(&mut params(&[])).unwrap();
        assert_eq!(ffl.eval(1.0).0, 0.0);
        assert_eq!(ffl.eval(1.7).0, 1.0);
        let tfl = tendon_force_length(&mut params(&[])).unwrap();
        let (_, hi) = tfl.domain();
        assert!(rel(tfl.eval(hi).0, 2.0 / 3.0, 1.0) < 1e-15);
        // Linear beyond the toe: 1 at strain 0.049.
        assert!(rel(tfl.eval(1.049).0, 1.0, 1.0) < 1e-14);
        // Monotone passive curves.
        for c in [&ffl, &tfl] {
            let (lo, hi) = c.domain();
            let mut last = -1.0;
            for i in 0..=1000 {
                let y = c.eval(lo + (hi - lo) * i as f64 / 1000.0).0;
                assert!(y >= last);
                last = y;
            }
        }
    }

    #[test]
    fn bad_parameters_are_named() {
        let e = active_force_length(&mut params(&[("shallow_ascending_slope", 5.0)])).unwrap_err();
        assert_eq!(e.field, "shallow_ascending_slope");
        let e = force_velocity(&mut params(&[("isometric_slope", 0.5)])).unwrap_err();
        assert_eq!(e.field, "isometric_slope");
        let e = fiber_force_length(&mut params(&[("curviness", 0.5)])).unwrap_err();
        assert!(e.allowed.contains("all three"), "{e}");
        let e =
            tendon_force_length(&mut params(&[("strain_at_one_norm_force", -0.01)])).unwrap_err();
        assert_eq!(e.field, "strain_at_one_norm_force");
    }
}
