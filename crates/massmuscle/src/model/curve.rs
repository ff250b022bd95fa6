//! The one interface of every characteristic curve of the model (in the
//! spirit of OpenSim's curve classes): force-length, force-velocity,
//! passive and tendon curves all answer the same questions, so the chain
//! asks a law for values and slopes without knowing which law it is.
//!
//! The built-in curves ([`super::curves`], the tendon of [`super::ends`])
//! implement [`Curve`]; the laws the chain holds ([`super::laws`]) are
//! enums over the built-in curves (statically dispatched: the inner loop
//! of the right-hand side stays inlined) and a [`SharedCurve`], any type
//! implementing [`Curve`], for the laws added later (OpenSim's families, or
//! a user's own, through the public API only).

use serde::{Serialize, Serializer};
use std::fmt;
use std::sync::Arc;

/// A normalised characteristic curve `y(x)` with its first derivative.
///
/// `x` is the curve's argument in the model's units (a strain, or a strain
/// rate in 1/s, negative when shortening), `y` a dimensionless multiplier
/// of the maximum isometric force.
pub trait Curve: fmt::Debug + Send + Sync + std::panic::RefUnwindSafe {
    /// A short name of the law and curve (written into outputs).
    fn name(&self) -> &str;

    /// Value and first derivative `(y, dy/dx)` at `x` (in [`domain`](Self::domain)).
    fn eval(&self, x: f64) -> (f64, f64);

    /// Value only.
    fn value(&self, x: f64) -> f64 {
        self.eval(x).0
    }

    /// An antiderivative `Y(x)` with `Y' = y` (up to a constant), where
    /// energy accounting needs one (passive and tendon curves); `None` if
    /// the curve does not provide it.
    fn integral(&self, _x: f64) -> Option<f64> {
        None
    }

    /// The interval of `x` on which the curve is defined (open ends may be
    /// infinite).
    fn domain(&self) -> (f64, f64) {
        (f64::NEG_INFINITY, f64::INFINITY)
    }

    /// For a curve with a kink at `x = 0` (the force-velocity curve at
    /// rest), the mean of its one-sided slopes there: the generalised
    /// derivative the Newton matrix takes for segments near rest. `None`
    /// for a curve that is smooth at 0.
    fn kink_mean_slope(&self) -> Option<f64> {
        None
    }
}

/// Any [`Curve`], shared: the extension point of the laws. Two shared
/// curves are equal when they are the same object.
#[derive(Clone)]
pub struct SharedCurve(pub Arc<dyn Curve>);

impl SharedCurve {
    /// Wraps `curve`.
    pub fn new(curve: impl Curve + 'static) -> Self {
        Self(Arc::new(curve))
    }
}

impl std::ops::Deref for SharedCurve {
    type Target = dyn Curve;
    fn deref(&self) -> &Self::Target {
        &*self.0
    }
}

impl fmt::Debug for SharedCurve {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

impl PartialEq for SharedCurve {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

impl Serialize for SharedCurve {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(2))?;
        m.serialize_entry("kind", "custom")?;
        m.serialize_entry("name", self.0.name())?;
        m.end()
    }
}

/// Checks a curve's derivative against central differences and its
/// integral against Simpson quadrature at `points` (inside its domain):
/// the largest relative mismatch of each, `(slope, integral)`. A tool for
/// the tests of every law, built-in or added.
pub fn consistency(curve: &dyn Curve, points: &[f64], h: f64) -> (f64, f64) {
    let rel = |a: f64, b: f64| (a - b).abs() / a.abs().max(b.abs()).max(1e-300);
    let mut worst = (0.0f64, 0.0f64);
    for &x in points {
        let (_, slope) = curve.eval(x);
        let fd = (curve.value(x + h) - curve.value(x - h)) / (2.0 * h);
        if slope.abs() > 1e-8 || fd.abs() > 1e-8 {
            worst.0 = worst.0.max(rel(slope, fd));
        }
        if let (Some(a), Some(b)) = (curve.integral(x - h), curve.integral(x + h)) {
            let simpson =
                (curve.value(x - h) + 4.0 * curve.value(x) + curve.value(x + h)) * h / 3.0;
            if simpson.abs() > 1e-12 {
                worst.1 = worst.1.max(rel(b - a, simpson));
            }
        }
    }
    worst
}
