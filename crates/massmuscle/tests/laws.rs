//! Force laws added through the public extension point only (issue 20):
//! any type implementing `model::Curve` goes into a muscle as a
//! `SharedCurve`, and the chain asks it for values and slopes. A copy of a
//! built-in curve behind the interface gives the built-in results bit for
//! bit; a different law gives different results that still balance their
//! energy.

use massmuscle::config::SimulationConfig;
use massmuscle::model::curve::consistency;
use massmuscle::model::{
    ActiveForceLength, Curve, ForceLengthLaw, ForceVelocity, PassiveLaw, SharedCurve,
};

fn plan(text: &str) -> massmuscle::config::SimulationPlan {
    SimulationConfig::from_toml_str(text)
        .unwrap()
        .resolve()
        .unwrap()
}

/// Otten's curve, reached only through the trait.
#[derive(Debug)]
struct OttenCopy(ActiveForceLength);

impl Curve for OttenCopy {
    fn name(&self) -> &str {
        "otten-copy"
    }
    fn eval(&self, x: f64) -> (f64, f64) {
        self.0.eval(x)
    }
}

/// A parabolic force-length law: `1 - (eps / w)^2`, zero beyond `|eps| = w`.
#[derive(Debug)]
struct Parabola {
    width: f64,
}

impl Curve for Parabola {
    fn name(&self) -> &str {
        "toy-parabola"
    }
    fn eval(&self, eps: f64) -> (f64, f64) {
        let u = eps / self.width;
        if u.abs() >= 1.0 {
            (0.0, 0.0)
        } else {
            (1.0 - u * u, -2.0 * u / self.width)
        }
    }
    fn domain(&self) -> (f64, f64) {
        (-1.0, f64::INFINITY)
    }
}

/// A quadratic passive law `k eps^2` when stretched, with its integral.
#[derive(Debug)]
struct QuadraticSpring {
    k: f64,
}

impl Curve for QuadraticSpring {
    fn name(&self) -> &str {
        "toy-spring"
    }
    fn eval(&self, eps: f64) -> (f64, f64) {
        if eps > 0.0 {
            (self.k * eps * eps, 2.0 * self.k * eps)
        } else {
            (0.0, 0.0)
        }
    }
    fn integral(&self, eps: f64) -> Option<f64> {
        Some(if eps > 0.0 {
            self.k * eps * eps * eps / 3.0
        } else {
            0.0
        })
    }
}

/// Hill's curve, reached only through the trait (with its kink).
#[derive(Debug)]
struct HillCopy(ForceVelocity);

impl Curve for HillCopy {
    fn name(&self) -> &str {
        "hill-copy"
    }
    fn eval(&self, x: f64) -> (f64, f64) {
        self.0.eval(x)
    }
    fn kink_mean_slope(&self) -> Option<f64> {
        Some(self.0.kink_mean_slope())
    }
}

#[test]
fn a_builtin_curve_behind_the_interface_gives_the_builtin_results_bit_for_bit() {
    for text in [
        "scale = 10\nactivation = 0.2\n",
        "fibre = \"slow\"\nprotocol = \"prestretch\"\nprestretch = 0.1\n",
        "protocol = \"sinusoid\"\nfrequency = 4\ncycles = 2\nmasses = 6\nexcitation = \"bursts\"\nburst-frequency = 4\n",
    ] {
        let builtin = plan(text);
        let mut custom = builtin.clone();
        custom.muscle.active_curve =
            ForceLengthLaw::Custom(SharedCurve::new(OttenCopy(ActiveForceLength::default())));
        custom.muscle.force_velocity_curve =
            Some(SharedCurve::new(HillCopy(builtin.muscle.force_velocity())));
        let a = massmuscle::simulate(&builtin, false).unwrap();
        let b = massmuscle::simulate(&custom, false).unwrap();
        assert_eq!(a.y_final, b.y_final, "{text}");
        assert_eq!(a.stats.steps, b.stats.steps, "{text}");
        assert_eq!(
            serde_json::to_value(&a.metrics).unwrap()["max_strain_rate"],
            serde_json::to_value(&b.metrics).unwrap()["max_strain_rate"],
            "{text}"
        );
    }
}

#[test]
fn a_new_law_changes_the_result_and_balances_its_energy() {
    let base = plan("scale = 5\nactivation = 0.5\nmasses = 8\n");
    let parabola = Parabola { width: 0.5 };
    let spring = QuadraticSpring { k: 2.0 };
    // The laws' own slopes and integral agree with differences.
    let points: Vec<f64> = (0..40).map(|k| -0.45 + 0.023 * k as f64).collect();
    let (slope, _) = consistency(&parabola, &points, 1e-6);
    assert!(slope < 1e-6, "{slope}");
    let (slope, integral) = consistency(&spring, &points, 1e-5);
    assert!(slope < 1e-6 && integral < 1e-9, "{slope} {integral}");
    let mut toy = base.clone();
    toy.muscle.active_curve = ForceLengthLaw::Custom(SharedCurve::new(parabola));
    toy.muscle.passive_curve = PassiveLaw::Custom(SharedCurve::new(spring));
    toy.energy = true;
    let a = massmuscle::simulate(&base, false).unwrap();
    let b = massmuscle::simulate(&toy, false).unwrap();
    let rate = |o: &massmuscle::Outcome| o.shortening().unwrap().max_strain_rate;
    assert!(rate(&a) < 0.0 && rate(&b) < 0.0);
    assert!(
        (rate(&a) - rate(&b)).abs() > 1e-3 * rate(&a).abs(),
        "{} vs {}",
        rate(&a),
        rate(&b)
    );
    let e = b.energy.expect("energy accounting");
    let scale = e.work_active.abs().max(e.kinetic.abs());
    assert!(e.residual.abs() < 1e-6 * scale, "{e:?}");
    // The passive work is the change of the law's integral (its energy).
    assert!(
        (e.passive_energy_released - e.work_passive).abs() < 1e-6 * scale,
        "{e:?}"
    );
    // The summary names the law.
    let json = serde_json::to_string(&toy.muscle.active_curve).unwrap();
    assert!(json.contains("toy-parabola"), "{json}");
}

#[test]
fn opensims_degroote_laws_drive_the_chain_through_the_same_interface() {
    use massmuscle::model::opensim::{law_of_strain, law_of_strain_rate};
    use std::collections::BTreeMap;
    let base = plan("scale = 5\nactivation = 0.5\nmasses = 8\n");
    let fl = law_of_strain("degroote2016", "active-force-length", BTreeMap::new()).unwrap();
    let fp = law_of_strain("degroote2016", "passive-force-length", BTreeMap::new()).unwrap();
    let fv = law_of_strain_rate(
        "degroote2016",
        "force-velocity",
        BTreeMap::new(),
        base.muscle.fibre.epsdot0.abs(),
    )
    .unwrap();
    // At the optimum the active law is 1 (its peak is 1.0011 at l = 1.013)
    // and the force-velocity law is 1 at rest and 0 at -v_max.
    assert!((fl.value(0.0) - 1.0).abs() < 1e-12, "{}", fl.value(0.0));
    assert!((fv.value(0.0) - 1.0).abs() < 1e-9, "{}", fv.value(0.0));
    assert!(fv.value(base.muscle.fibre.epsdot0).abs() < 1e-3);
    let points: Vec<f64> = (0..30).map(|k| -0.3 + 0.02 * k as f64).collect();
    assert!(consistency(&*fl, &points, 1e-6).0 < 1e-5);
    let rates: Vec<f64> = (0..30).map(|k| -9.0 + 0.6 * k as f64).collect();
    assert!(consistency(&*fv, &rates, 1e-6).0 < 1e-5);
    let mut p = base.clone();
    p.muscle.active_curve = ForceLengthLaw::Custom(fl);
    p.muscle.passive_curve = PassiveLaw::Custom(fp);
    p.muscle.force_velocity_curve = Some(fv);
    p.energy = true;
    let o = massmuscle::simulate(&p, false).unwrap();
    let m = o.shortening().unwrap();
    assert_eq!(m.status, massmuscle::Status::Ok, "{m:?}");
    // A light muscle shortens at close to its unloaded rate.
    assert!(
        m.max_strain_rate_ratio > 0.5 && m.max_strain_rate_ratio < 1.1,
        "{m:?}"
    );
    let e = o.energy.unwrap();
    assert!(e.residual.abs() < 1e-6 * e.work_active.abs(), "{e:?}");
}
