//! Radau IIA's order reduction in a moderately stiff mode, and the error
//! control that accounts for it (`RadauOptions::order_reduction_control`).
//!
//! Prothero and Robinson's problem `y' = lambda (y - g(t)) + g'(t)` has the
//! exact solution `y = g(t)` from `y(0) = g(0)` for any `lambda`. With
//! `lambda` of -2000 1/s and a slow `g` the steps grow until `h lambda` is
//! a few, where Radau IIA's error is governed by its stage order (3), not
//! its order (5): RADAU5's tolerance mapping, which assumes order 5, lets
//! an error through that is tens of times the tolerance asked for.

use massmuscle::solve::{BandMatrix, Bandwidth, DomainError, OdeSystem, Radau5, RadauOptions};

/// Two uncoupled Prothero-Robinson components: one moderately stiff, one
/// not stiff at all, so the control must tighten for the first only where
/// it dominates.
struct ProtheroRobinson {
    lambda: [f64; 2],
    omega: f64,
}

impl ProtheroRobinson {
    fn g(&self, t: f64) -> f64 {
        (self.omega * t).sin() + 2.0
    }
    fn dg(&self, t: f64) -> f64 {
        self.omega * (self.omega * t).cos()
    }
}

impl OdeSystem for ProtheroRobinson {
    fn dim(&self) -> usize {
        2
    }
    fn bandwidth(&self) -> Bandwidth {
        Bandwidth { lower: 0, upper: 0 }
    }
    fn rhs(&self, t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), DomainError> {
        for i in 0..2 {
            dy[i] = self.lambda[i] * (y[i] - self.g(t)) + self.dg(t);
        }
        Ok(())
    }
    fn jacobian(&self, _t: f64, _y: &[f64], j: &mut BandMatrix<f64>) -> Result<(), DomainError> {
        j.set(0, 0, self.lambda[0]);
        j.set(1, 1, self.lambda[1]);
        Ok(())
    }
}

/// Largest relative error over the accepted steps, and the step count.
fn run(sys: &ProtheroRobinson, rtol: f64, control: bool) -> (f64, usize) {
    let y0 = [sys.g(0.0), sys.g(0.0)];
    let opts = RadauOptions {
        rtol,
        atol: vec![rtol],
        order_reduction_control: control,
        ..Default::default()
    };
    let mut ode = Radau5::new(sys, 0.0, &y0, 1.0, opts).unwrap();
    let mut worst: f64 = 0.0;
    while ode.step().unwrap() {
        let exact = sys.g(ode.t());
        for y in ode.y() {
            worst = worst.max((y - exact).abs() / exact);
        }
    }
    (worst, ode.stats().steps)
}

#[test]
fn the_control_holds_a_moderately_stiff_mode_near_the_tolerance() {
    let stiff = ProtheroRobinson {
        lambda: [-2000.0, -2000.0],
        omega: 5.0,
    };
    for rtol in [1e-6, 1e-8] {
        let (off, steps_off) = run(&stiff, rtol, false);
        let (on, steps_on) = run(&stiff, rtol, true);
        println!(
            "rtol {rtol:e}: error {off:.2e} ({steps_off} steps) without, {on:.2e} ({steps_on} steps) with"
        );
        // The mapping alone misses the tolerance by far ...
        assert!(off > 5.0 * rtol, "rtol {rtol}: {off:e}");
        // ... the control brings it within a few times rtol (measured: 29x
        // and 121x without, 4.4x and 3.1x with), for more steps.
        assert!(on < 10.0 * rtol, "rtol {rtol}: {on:e}");
        assert!(on < off / 5.0);
        assert!(steps_on > steps_off);
    }
}

#[test]
fn the_control_leaves_a_non_stiff_solution_about_as_it_was() {
    // |h lambda| stays far below gamma (3.6): rho stays near 1, so the
    // steps barely change and the error stays within the tolerance.
    let mild = ProtheroRobinson {
        lambda: [-1.0, -0.5],
        omega: 5.0,
    };
    let (off, steps_off) = run(&mild, 1e-8, false);
    let (on, steps_on) = run(&mild, 1e-8, true);
    println!(
        "non-stiff: error {off:.2e} ({steps_off} steps) without, {on:.2e} ({steps_on} steps) with"
    );
    assert!(off < 1e-8 && on < 1e-8, "{off:e} {on:e}");
    assert!(
        (steps_on as f64) < 1.3 * steps_off as f64,
        "{steps_on} against {steps_off}"
    );
}
