//! Checks that follow from the model (docs/model.md section 7): the massless
//! limit, energy balance, convergence in tolerance and in N, the study's
//! trends, dimensional analysis, and simulation II's root.

use massmuscle::config::{ProtocolKind, SimulationConfig, SimulationPlan};
use massmuscle::protocol::{simulate, Status};

/// The free-contraction metrics of a simulation I or II.
fn peak(o: &massmuscle::Outcome) -> &massmuscle::protocol::ShorteningMetrics {
    o.shortening().expect("a free contraction")
}

fn plan(fibre: &str, scale: f64, activation: f64) -> SimulationPlan {
    SimulationConfig {
        fibre: Some(fibre.parse().unwrap()),
        scale: Some(scale),
        activation: Some(activation),
        ..Default::default()
    }
    .resolve()
    .unwrap()
}

fn ratio(p: &SimulationPlan) -> f64 {
    let o = simulate(p, false).unwrap();
    assert!(peak(&o).max_strain_rate.is_finite());
    peak(&o).max_strain_rate_ratio
}

/// With the load equal to the passive force at optimal length, a massless
/// muscle needs no active force, so Fv = 0 and its strain rate is epsdot0:
/// the ratio must tend to 1 as the mass goes to 0. (docs/model.md's default load
/// 0.01 F0 is only approximately Fp(0) = exp(-4.606) = 0.0099917 F0; with
/// it the limit is the massless force balance, 1 - 2.7e-4 for slow fibres
/// at q = 0.2, which the next test checks.)
#[test]
fn massless_limit_ratio_tends_to_one_at_every_activation() {
    let passive_at_optimum = massmuscle::model::PassiveForceLength::default().value(0.0);
    for fibre in ["slow", "fast"] {
        for q in [0.2, 0.5, 1.0] {
            let mut gaps = vec![];
            for scale in [1.0, 0.1, 0.01, 0.001] {
                let mut p = plan(fibre, scale, q);
                p.muscle.load = passive_at_optimum;
                let o = simulate(&p, false).unwrap();
                assert_eq!(o.status(), Status::Ok);
                gaps.push((1.0 - peak(&o).max_strain_rate_ratio).abs());
            }
            println!("{fibre} q={q}: |1 - ratio| at scales 1, 0.1, 0.01, 0.001: {gaps:?}");
            assert!(gaps.windows(2).all(|w| w[1] < w[0]), "{gaps:?}");
            // The deficit falls like the mass ratio to the 2/3 (time scale ~ scale^2).
            assert!(gaps[3] < 1e-5, "{gaps:?}");
        }
    }
    // A tiny custom mass through the density (scale 1).
    let mut tiny = SimulationConfig {
        density: Some(1e-3),
        activation: Some(0.2),
        ..Default::default()
    }
    .resolve()
    .unwrap();
    tiny.muscle.load = passive_at_optimum;
    let r = ratio(&tiny);
    assert!((r - 1.0).abs() < 1e-4, "{r}");
}

#[test]
fn massless_limit_matches_the_force_balance_at_other_loads() {
    // The massless strain rate solves q Fa(0) Fv + Fp(0) = load.
    for (q, load) in [
        (1.0, 0.3),
        (0.5, 0.2),
        (0.2, 0.05),
        (0.2, 0.01),
        (1.0, 0.01),
    ] {
        let p = SimulationConfig {
            scale: Some(1e-3),
            activation: Some(q),
            load: Some(load),
            ..Default::default()
        }
        .resolve()
        .unwrap();
        let expected = p.muscle.massless_strain_rate(0.0).unwrap();
        let o = simulate(&p, false).unwrap();
        let rel = (peak(&o).max_strain_rate / expected - 1.0).abs();
        println!(
            "q={q} load={load}: {} vs massless {expected} (rel {rel:.2e})",
            peak(&o).max_strain_rate
        );
        assert!(rel < 1e-3, "{rel}");
    }
}

#[test]
fn energy_balance_holds_to_the_integration_tolerance() {
    for (fibre, scale, q) in [("fast", 1.0, 0.2), ("slow", 25.0, 0.2), ("fast", 10.0, 1.0)] {
        for rtol in [1e-6, 1e-9] {
            let mut p = plan(fibre, scale, q);
            p.solver.rtol = rtol;
            p.solver.atol = rtol * 1e-2;
            // Run well past the peak so that all energy terms are large.
            p.stop.t_end = Some(0.5 / p.muscle.fibre.epsdot0.abs());
            p.stop.strain_limit = -0.99;
            let o = simulate(&p, false).unwrap();
            let e = o.energy.expect("energy accounting is on by default");
            let scale_j = e
                .work_active
                .abs()
                .max(e.work_passive.abs())
                .max(e.work_load.abs());
            let rel = e.residual.abs() / scale_j;
            let passive_rel = (e.work_passive - e.passive_energy_released).abs() / scale_j;
            println!("{fibre} s={scale} q={q} rtol={rtol:e}: KE={:.3e} J, residual/work {rel:.1e}, passive {passive_rel:.1e}", e.kinetic);
            assert!(rel < 10.0 * rtol, "energy residual {rel}");
            assert!(
                passive_rel < 10.0 * rtol,
                "passive work vs stored energy {passive_rel}"
            );
            assert!(e.work_active > 0.0 && e.work_load < 0.0);
        }
    }
}

#[test]
fn results_converge_as_rtol_tightens() {
    for (fibre, scale, q) in [("fast", 1.0, 0.2), ("slow", 25.0, 0.2), ("fast", 25.0, 1.0)] {
        let at = |rtol: f64| {
            let mut p = plan(fibre, scale, q);
            p.solver.rtol = rtol;
            p.solver.atol = rtol * 1e-2;
            peak(&simulate(&p, false).unwrap()).max_strain_rate
        };
        let reference = at(1e-13);
        let errs: Vec<f64> = [1e-5, 1e-7, 1e-9, 1e-11]
            .iter()
            .map(|&r| (at(r) / reference - 1.0).abs())
            .collect();
        println!("{fibre} s={scale} q={q}: rel error at rtol 1e-5, 1e-7, 1e-9, 1e-11: {errs:?}");
        assert!(errs[0] > errs[2] && errs[1] > errs[3], "{errs:?}");
        assert!(errs[2] < 1e-8);
        // The defaults meet the documented accuracy.
        let default = peak(&simulate(&plan(fibre, scale, q), false).unwrap()).max_strain_rate;
        assert!((default / reference - 1.0).abs() < 1e-7);
    }
}

#[test]
fn results_converge_as_the_number_of_masses_grows() {
    // The continuum limit: from N = 16 on, successive differences shrink,
    // approaching first order in 1/N (below N = 16 the behaviour is
    // pre-asymptotic: N = 4 to 8 moves the fast case by 1.4e-3, then the
    // sign of the correction settles).
    for (fibre, scale, q) in [("fast", 10.0, 0.5), ("slow", 25.0, 0.2)] {
        let values: Vec<f64> = [16usize, 32, 64, 128, 256]
            .iter()
            .map(|&n| {
                let mut p = plan(fibre, scale, q);
                p.muscle.masses = n;
                ratio(&p)
            })
            .collect();
        let diffs: Vec<f64> = values.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
        let orders: Vec<f64> = diffs.windows(2).map(|d| (d[0] / d[1]).log2()).collect();
        println!("{fibre} s={scale} q={q}: ratio at N=16..256 {values:.7?}; observed order in N {orders:.2?}");
        assert!(diffs.windows(2).all(|d| d[1] < d[0]), "{diffs:?}");
        assert!(orders.iter().all(|&o| o > 0.4 && o < 3.0), "{orders:?}");
        assert!(diffs[diffs.len() - 1] < 3e-4, "{diffs:?}");
    }
}

#[test]
fn ratio_falls_with_size_and_lower_activation_more_for_fast_fibres() {
    let scales = [1.0, 5.0, 10.0, 15.0];
    for fibre in ["slow", "fast"] {
        for q in [0.2, 0.6, 1.0] {
            let r: Vec<f64> = scales.iter().map(|&s| ratio(&plan(fibre, s, q))).collect();
            assert!(r.windows(2).all(|w| w[1] < w[0]), "{fibre} q={q}: {r:?}");
        }
        for s in scales {
            let r: Vec<f64> = [1.0, 0.6, 0.2]
                .iter()
                .map(|&q| ratio(&plan(fibre, s, q)))
                .collect();
            assert!(r.windows(2).all(|w| w[1] < w[0]), "{fibre} s={s}: {r:?}");
        }
    }
    for s in scales {
        for q in [0.2, 1.0] {
            let slow = 1.0 - ratio(&plan("slow", s, q));
            let fast = 1.0 - ratio(&plan("fast", s, q));
            assert!(
                fast > slow,
                "s={s} q={q}: fast deficit {fast} vs slow {slow}"
            );
        }
    }
}

#[test]
fn equal_inertia_number_gives_identical_normalised_results() {
    // Pi = |epsdot0| L0 sqrt(rho/sigma0): slow (epsdot0 = -5) at scale 20
    // against a custom fibre with epsdot0 = -10 and the slow k at scale 10.
    let slow = plan("slow", 20.0, 0.4);
    let custom = SimulationConfig {
        epsdot0: Some(-10.0),
        curvature: Some(0.18),
        scale: Some(10.0),
        activation: Some(0.4),
        ..Default::default()
    }
    .resolve()
    .unwrap();
    assert!((slow.muscle.inertia_number() - custom.muscle.inertia_number()).abs() < 1e-12);
    let a = simulate(&slow, false).unwrap();
    let b = simulate(&custom, false).unwrap();
    assert!((peak(&a).max_strain_rate_ratio - peak(&b).max_strain_rate_ratio).abs() < 1e-8);
    assert!((peak(&a).length_at_peak - peak(&b).length_at_peak).abs() < 1e-6);
    let (ta, tb) = (peak(&a).t_peak * 5.0, peak(&b).t_peak * 10.0);
    assert!(
        (ta / tb - 1.0).abs() < 1e-5,
        "normalised peak times {ta} vs {tb}"
    );
    // And a different Pi does change the answer.
    let other = simulate(&plan("slow", 10.0, 0.4), false).unwrap();
    assert!((peak(&other).max_strain_rate_ratio - peak(&a).max_strain_rate_ratio).abs() > 1e-3);
}

#[test]
fn simulation_two_auto_puts_the_peak_at_optimal_length() {
    for (fibre, scale, q) in [("fast", 1.0, 0.2), ("slow", 5.0, 0.6), ("fast", 25.0, 1.0)] {
        let mut p = plan(fibre, scale, q);
        p.protocol = ProtocolKind::Prestretch;
        let o = simulate(&p, false).unwrap();
        assert_eq!(o.status(), Status::Ok);
        // Without a trajectory the answer is looked up among the search's
        // runs; with one it is run again: the same bits and the same
        // solver counts either way.
        let recorded = simulate(&p, true).unwrap();
        assert_eq!(peak(&recorded), peak(&o));
        assert_eq!(recorded.integrations, o.integrations);
        assert_eq!(recorded.stats, o.stats);
        let eps = peak(&o).prestretch.unwrap();
        assert!(eps > 0.0 && eps <= 0.5);
        assert!(
            (peak(&o).length_at_peak - 1.0).abs() < 1e-8,
            "{}",
            peak(&o).length_at_peak
        );
        // Re-running with that prestretch fixed gives the same peak at L0.
        let mut fixed = p.clone();
        fixed.prestretch = Some(eps);
        let f = simulate(&fixed, false).unwrap();
        assert!((peak(&f).length_at_peak - 1.0).abs() < 1e-8);
        assert_eq!(peak(&f).max_strain_rate, peak(&o).max_strain_rate);
        // A smaller prestretch peaks short of L0, a larger one beyond it:
        // the root is a genuine crossing.
        fixed.prestretch = Some(eps * 0.9);
        assert!(peak(&simulate(&fixed, false).unwrap()).length_at_peak < 1.0);
        fixed.prestretch = Some((eps * 1.1).min(0.5));
        assert!(peak(&simulate(&fixed, false).unwrap()).length_at_peak > 1.0);
    }
}

#[test]
fn simulation_two_reports_unreachable_with_the_best_it_found() {
    let mut p = plan("fast", 25.0, 0.2);
    p.protocol = ProtocolKind::Prestretch;
    let o = simulate(&p, false).unwrap();
    assert_eq!(o.status(), Status::Unreachable);
    assert!(peak(&o).prestretch.unwrap() > 0.0);
    let residual = peak(&o).prestretch_residual.unwrap();
    assert!(residual.abs() > 1e-3 && residual.is_finite());
}

#[test]
fn switching_energy_accounting_off_changes_nothing_else() {
    let mut p = plan("slow", 7.0, 0.4);
    let with = simulate(&p, false).unwrap();
    p.energy = false;
    let without = simulate(&p, false).unwrap();
    assert!(with.energy.is_some() && without.energy.is_none());
    assert_eq!(peak(&with).max_strain_rate, peak(&without).max_strain_rate);
    assert_eq!(with.stats.steps, without.stats.steps);
    // Recording keeps the work columns, so it integrates them anyway.
    assert!(simulate(&p, true).unwrap().energy.is_some());
}

/// Segments leaving rest make simplified Newton converge only linearly
/// (rate about 0.5, see `NEWTON_ITERATIONS_AT_KINK`); the solver must absorb
/// that with extra iterations, not with a cascade of step cuts. With
/// RADAU5's 7 iterations this case had 374 Newton failures in 412 steps.
#[test]
fn segments_leaving_rest_do_not_cause_cascades_of_newton_failures() {
    let mut p = plan("fast", 1.0, 0.2);
    p.muscle.masses = 1024;
    p.solver.rtol = 2e-9;
    p.solver.atol = 2e-11;
    p.stop.t_end = Some(0.02);
    p.energy = false;
    let o = simulate(&p, false).unwrap();
    let s = o.stats;
    println!("N = 1024, rtol 2e-9: {s:?}");
    assert!(s.newton_failures * 5 < s.steps, "{s:?}");
    assert!(s.steps < 400, "{s:?}");
}
