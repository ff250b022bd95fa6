//! The Radau IIA integrator on textbook stiff problems with known answers.
//! Reference values: the IVP test set of Mazzia and Magherini (Van der Pol,
//! eps = 1e-6 at t = 2) and Hairer and Wanner (Robertson at t = 40), both
//! confirmed here against scipy's Radau at rtol 1e-13.

use massmuscle::solve::{BandMatrix, Bandwidth, DomainError, OdeSystem, Radau5, RadauOptions};

fn integrate<S: OdeSystem>(
    sys: &S,
    y0: &[f64],
    t_end: f64,
    rtol: f64,
    atol: Vec<f64>,
) -> (Vec<f64>, massmuscle::solve::SolverStats) {
    let opts = RadauOptions {
        rtol,
        atol,
        ..Default::default()
    };
    let mut ode = Radau5::new(sys, 0.0, y0, t_end, opts).unwrap();
    while ode.step().unwrap() {}
    assert_eq!(ode.t(), t_end);
    (ode.y().to_vec(), ode.stats())
}

/// Van der Pol in Hairer's scaling: y1' = y2, y2' = ((1 - y1^2) y2 - y1)/eps.
struct VanDerPol {
    eps: f64,
}

impl OdeSystem for VanDerPol {
    fn dim(&self) -> usize {
        2
    }
    fn bandwidth(&self) -> Bandwidth {
        Bandwidth { lower: 1, upper: 1 }
    }
    fn rhs(&self, _t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), DomainError> {
        dy[0] = y[1];
        dy[1] = ((1.0 - y[0] * y[0]) * y[1] - y[0]) / self.eps;
        Ok(())
    }
    fn jacobian(&self, _t: f64, y: &[f64], j: &mut BandMatrix<f64>) -> Result<(), DomainError> {
        j.set(0, 1, 1.0);
        j.set(1, 0, (-2.0 * y[0] * y[1] - 1.0) / self.eps);
        j.set(1, 1, (1.0 - y[0] * y[0]) / self.eps);
        Ok(())
    }
}

#[test]
fn van_der_pol_mu_1000_matches_reference() {
    let reference = [1.706167732170469, -0.8928097010248125];
    let mut previous_error = f64::INFINITY;
    for rtol in [1e-6, 1e-8, 1e-10] {
        let (y, stats) = integrate(&VanDerPol { eps: 1e-6 }, &[2.0, 0.0], 2.0, rtol, vec![rtol]);
        let err = (y[0] - reference[0])
            .abs()
            .max((y[1] - reference[1]).abs() / 1.0);
        println!("vdp rtol {rtol:e}: error {err:.2e}, {stats:?}");
        assert!(err < 300.0 * rtol, "rtol {rtol}: error {err}");
        assert!(err < previous_error, "error must fall as rtol tightens");
        previous_error = err;
        assert!(stats.steps < 20_000);
    }
}

/// Robertson's chemical kinetics: the classical stiff test with a linear
/// invariant y1 + y2 + y3 = 1 that Runge-Kutta methods preserve exactly.
struct Robertson;

impl OdeSystem for Robertson {
    fn dim(&self) -> usize {
        3
    }
    fn bandwidth(&self) -> Bandwidth {
        Bandwidth { lower: 2, upper: 2 }
    }
    fn rhs(&self, _t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), DomainError> {
        dy[0] = -0.04 * y[0] + 1e4 * y[1] * y[2];
        dy[2] = 3e7 * y[1] * y[1];
        dy[1] = -dy[0] - dy[2];
        Ok(())
    }
    fn jacobian(&self, _t: f64, y: &[f64], j: &mut BandMatrix<f64>) -> Result<(), DomainError> {
        j.set(0, 0, -0.04);
        j.set(0, 1, 1e4 * y[2]);
        j.set(0, 2, 1e4 * y[1]);
        j.set(2, 1, 6e7 * y[1]);
        j.set(1, 0, 0.04);
        j.set(1, 1, -1e4 * y[2] - 6e7 * y[1]);
        j.set(1, 2, -1e4 * y[1]);
        Ok(())
    }
}

#[test]
fn robertson_matches_reference_and_conserves_mass() {
    let reference = [0.7158270687194, 9.18553476455778e-6, 0.28416374574583];
    let (y, stats) = integrate(
        &Robertson,
        &[1.0, 0.0, 0.0],
        40.0,
        1e-9,
        vec![1e-11, 1e-15, 1e-11],
    );
    println!("robertson: {y:?} {stats:?}");
    assert!((y[0] - reference[0]).abs() < 1e-8);
    assert!((y[1] - reference[1]).abs() < 1e-8 * reference[1]);
    assert!((y[2] - reference[2]).abs() < 1e-8);
    assert!((y.iter().sum::<f64>() - 1.0).abs() < 1e-13);
    // And the long-time behaviour, to t = 4e10 (y2 ~ 2e-13 there).
    let (y, _) = integrate(
        &Robertson,
        &[1.0, 0.0, 0.0],
        4e10,
        1e-8,
        vec![1e-14, 1e-20, 1e-14],
    );
    assert!((y[0] - 5.20834516e-8).abs() < 1e-3 * 5.2e-8, "{y:?}");
    assert!((y.iter().sum::<f64>() - 1.0).abs() < 1e-12);
}

/// The semi-discrete heat equation u' = D2 u on a grid of n points with
/// Dirichlet ends: each sine mode decays as exp(-mu_k t) exactly. Stiff
/// (mu_max / mu_1 ~ 4 n^2 / pi^2) and tridiagonal.
struct Heat {
    n: usize,
    coeff: f64,
}

impl OdeSystem for Heat {
    fn dim(&self) -> usize {
        self.n
    }
    fn bandwidth(&self) -> Bandwidth {
        Bandwidth { lower: 1, upper: 1 }
    }
    fn rhs(&self, _t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), DomainError> {
        for i in 0..self.n {
            let left = if i > 0 { y[i - 1] } else { 0.0 };
            let right = if i + 1 < self.n { y[i + 1] } else { 0.0 };
            dy[i] = self.coeff * (left - 2.0 * y[i] + right);
        }
        Ok(())
    }
    fn jacobian(&self, _t: f64, _y: &[f64], j: &mut BandMatrix<f64>) -> Result<(), DomainError> {
        for i in 0..self.n {
            j.set(i, i, -2.0 * self.coeff);
            if i > 0 {
                j.set(i, i - 1, self.coeff);
            }
            if i + 1 < self.n {
                j.set(i, i + 1, self.coeff);
            }
        }
        Ok(())
    }
}

#[test]
fn linear_heat_equation_matches_exact_decay_and_is_order_five() {
    let n = 200;
    let dx = 1.0 / (n + 1) as f64;
    let sys = Heat {
        n,
        coeff: 1.0 / (dx * dx),
    };
    // Two modes: a slow one and a stiff one (decays at once).
    let (k1, k2) = (1.0, 150.0);
    let mode = |k: f64, i: usize| (k * std::f64::consts::PI * (i + 1) as f64 * dx).sin();
    let mu = |k: f64| 4.0 / (dx * dx) * (k * std::f64::consts::PI * dx / 2.0).sin().powi(2);
    let y0: Vec<f64> = (0..n).map(|i| mode(k1, i) + mode(k2, i)).collect();
    let t_end = 0.1;
    let exact: Vec<f64> = (0..n)
        .map(|i| (-mu(k1) * t_end).exp() * mode(k1, i) + (-mu(k2) * t_end).exp() * mode(k2, i))
        .collect();
    let mut errors = vec![];
    for rtol in [1e-5, 1e-7, 1e-9] {
        let (y, stats) = integrate(&sys, &y0, t_end, rtol, vec![rtol * 1e-2]);
        let err = y
            .iter()
            .zip(&exact)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        println!(
            "heat rtol {rtol:e}: max error {err:.2e}, {} steps",
            stats.steps
        );
        errors.push((err, stats.steps));
        assert!(
            err < 100.0 * rtol * (-mu(k1) * t_end).exp(),
            "rtol {rtol}: {err}"
        );
    }
    // Error against steps: for an order-5 method, log(err)/log(steps)
    // between successive tolerances is about -5 (allow -3.5 to -7).
    for w in errors.windows(2) {
        let slope = (w[1].0 / w[0].0).ln() / (w[1].1 as f64 / w[0].1 as f64).ln();
        println!("observed order {:.2}", -slope);
        assert!(slope < -3.5 && slope > -7.5, "slope {slope}");
    }
}

/// Dense output: the collocation polynomial reproduces a cubic solution
/// (y''' constant) exactly inside a step.
struct Cubic;

impl OdeSystem for Cubic {
    fn dim(&self) -> usize {
        1
    }
    fn bandwidth(&self) -> Bandwidth {
        Bandwidth { lower: 0, upper: 0 }
    }
    fn rhs(&self, t: f64, _y: &[f64], dy: &mut [f64]) -> Result<(), DomainError> {
        dy[0] = 3.0 * t * t - 2.0 * t + 0.5;
        Ok(())
    }
    fn jacobian(&self, _t: f64, _y: &[f64], _j: &mut BandMatrix<f64>) -> Result<(), DomainError> {
        Ok(())
    }
}

#[test]
fn dense_output_is_exact_for_polynomials_of_degree_three() {
    let opts = RadauOptions {
        rtol: 1e-6,
        atol: vec![1e-6],
        h_initial: Some(0.3),
        ..Default::default()
    };
    let mut ode = Radau5::new(&Cubic, 0.0, &[1.0], 2.0, opts).unwrap();
    let exact = |t: f64| t * t * t - t * t + 0.5 * t + 1.0;
    while ode.step().unwrap() {
        let (a, b) = (ode.t_prev(), ode.t());
        let mut out = [0.0];
        for k in 0..=10 {
            let t = a + (b - a) * k as f64 / 10.0;
            ode.dense_output(t, &mut out);
            assert!(
                (out[0] - exact(t)).abs() < 1e-12,
                "t = {t}: {} vs {}",
                out[0],
                exact(t)
            );
        }
    }
}

/// A stiff damped oscillator forced by a driver state that decays on its
/// own: `x' = v`, `v' = -k x - c v + s`, `s' = -mu s`. Declared with the
/// driver as a border (`driver_dim = 1`) or as an ordinary third state
/// with a full band, the integrator must give the same solution (and the
/// exact one: the system is linear).
struct Forced {
    bordered: bool,
    second_order: bool,
}

const K: f64 = 1e4;
const C: f64 = 2e3;
const MU: f64 = 50.0;

impl OdeSystem for Forced {
    fn dim(&self) -> usize {
        3
    }
    fn bandwidth(&self) -> Bandwidth {
        if self.bordered {
            Bandwidth { lower: 1, upper: 1 }
        } else {
            Bandwidth { lower: 2, upper: 2 }
        }
    }
    fn driver_dim(&self) -> usize {
        usize::from(self.bordered)
    }
    fn rhs(&self, _t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), DomainError> {
        dy[0] = y[1];
        dy[1] = -K * y[0] - C * y[1] + y[2];
        dy[2] = -MU * y[2];
        Ok(())
    }
    fn jacobian(&self, _t: f64, _y: &[f64], jac: &mut BandMatrix<f64>) -> Result<(), DomainError> {
        jac.set(0, 1, 1.0);
        jac.set(1, 0, -K);
        jac.set(1, 1, -C);
        if !self.bordered {
            jac.set(1, 2, 1.0);
            jac.set(2, 2, -MU);
        }
        Ok(())
    }
    fn driver_jacobian(
        &self,
        _t: f64,
        _y: &[f64],
        coupling: &mut [f64],
        block: &mut [f64],
    ) -> Result<(), DomainError> {
        coupling[1] = 1.0;
        block[0] = -MU;
        Ok(())
    }
    fn second_order_bandwidth(&self) -> Option<Bandwidth> {
        (self.bordered && self.second_order).then_some(Bandwidth { lower: 0, upper: 0 })
    }
    fn acceleration_jacobian(
        &self,
        _t: f64,
        _y: &[f64],
        da_dx: &mut BandMatrix<f64>,
        da_dv: &mut BandMatrix<f64>,
    ) -> Result<(), DomainError> {
        da_dx.set(0, 0, -K);
        da_dv.set(0, 0, -C);
        Ok(())
    }
}

#[test]
fn a_bordered_driver_state_gives_the_same_solution_as_a_full_band() {
    let y0 = [0.0, 0.0, 1.0];
    let t_end = 0.1;
    let atol = vec![1e-12];
    let (full, s_full) = integrate(
        &Forced {
            bordered: false,
            second_order: false,
        },
        &y0,
        t_end,
        1e-10,
        atol.clone(),
    );
    let (band, s_band) = integrate(
        &Forced {
            bordered: true,
            second_order: false,
        },
        &y0,
        t_end,
        1e-10,
        atol.clone(),
    );
    let (half, s_half) = integrate(
        &Forced {
            bordered: true,
            second_order: true,
        },
        &y0,
        t_end,
        1e-10,
        atol,
    );
    for k in 0..3 {
        assert!(
            (full[k] - band[k]).abs() <= 1e-13 * (1.0 + full[k].abs()),
            "{full:?} vs {band:?}"
        );
        assert!(
            (full[k] - half[k]).abs() <= 1e-13 * (1.0 + full[k].abs()),
            "{full:?} vs {half:?}"
        );
    }
    // Same Newton systems up to rounding: the same step sequence.
    assert_eq!(s_full.steps, s_band.steps);
    assert_eq!(s_full.steps, s_half.steps);
    // The exact solution: s = e^(-mu t); x from the forced oscillator's
    // modes r1, r2 (roots of r^2 + C r + K) and the particular part.
    let disc = (C * C - 4.0 * K).sqrt();
    let (r1, r2) = ((-C + disc) / 2.0, (-C - disc) / 2.0);
    let p = 1.0 / (MU * MU - C * MU + K); // x_p = p e^(-mu t)
                                          // x(0) = 0 and v(0) = 0 fix the homogeneous coefficients.
    let a2 = (-p * (-MU) + p * r1) / (r2 - r1);
    let a1 = -p - a2;
    let x = |t: f64| a1 * (r1 * t).exp() + a2 * (r2 * t).exp() + p * (-MU * t).exp();
    assert!((full[2] - (-MU * t_end).exp()).abs() < 1e-10);
    assert!(
        (full[0] - x(t_end)).abs() < 1e-9 * x(t_end).abs(),
        "{} vs {}",
        full[0],
        x(t_end)
    );
}

/// A slow state with a fast quadrature: y' = -y, and q' = cos(omega t) y.
/// The state alone lets the steps grow far beyond the integrand's period;
/// with the quadrature under error control its error follows rtol.
struct FastQuadrature {
    omega: f64,
}

impl OdeSystem for FastQuadrature {
    fn dim(&self) -> usize {
        1
    }
    fn bandwidth(&self) -> Bandwidth {
        Bandwidth { lower: 0, upper: 0 }
    }
    fn rhs(&self, _t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), DomainError> {
        dy[0] = -y[0];
        Ok(())
    }
    fn jacobian(&self, _t: f64, _y: &[f64], j: &mut BandMatrix<f64>) -> Result<(), DomainError> {
        j.set(0, 0, -1.0);
        Ok(())
    }
    fn quadrature_dim(&self) -> usize {
        1
    }
    fn quadrature(&self, t: f64, y: &[f64], g: &mut [f64]) {
        g[0] = (self.omega * t).cos() * y[0];
    }
}

#[test]
fn quadratures_under_error_control_follow_rtol() {
    let sys = FastQuadrature { omega: 40.0 };
    let t_end: f64 = 3.0;
    // int_0^T cos(w t) e^-t dt = Re[(e^{(iw - 1) T} - 1) / (iw - 1)]
    //   = (1 - e^-T cos(wT) + w e^-T sin(wT)) / (1 + w^2).
    let exact = {
        let (w, decay) = (sys.omega, (-t_end).exp());
        (1.0 - decay * (w * t_end).cos() + w * decay * (w * t_end).sin()) / (1.0 + w * w)
    };
    let run = |rtol: f64, controlled: bool| {
        let opts = RadauOptions {
            rtol,
            atol: vec![rtol],
            quadrature_atol: controlled.then(|| vec![rtol]),
            ..Default::default()
        };
        let mut ode = Radau5::new(&sys, 0.0, &[1.0], t_end, opts).unwrap();
        while ode.step().unwrap() {}
        ((ode.quadratures()[0] - exact).abs(), ode.stats().steps)
    };
    for rtol in [1e-6, 1e-8] {
        let (err, steps) = run(rtol, true);
        let (loose, loose_steps) = run(rtol, false);
        println!("rtol {rtol:e}: controlled {err:.2e} in {steps} steps, riding along {loose:.2e} in {loose_steps}");
        assert!(err < 10.0 * rtol, "rtol {rtol:e}: {err:e}");
        assert!(loose > 100.0 * err, "the control must matter here");
    }
}
