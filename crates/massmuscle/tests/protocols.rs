//! The length-controlled protocols and the series tendon (docs/model.md
//! 11), and energy and efficiency (12): exact identities, energy balance,
//! the loop area, the passive and massless limits, the tendon's limits.

use massmuscle::config::SimulationConfig;
use massmuscle::model::chain::work;
use massmuscle::protocol::length::chain_of;
use massmuscle::protocol::{simulate, Metrics, Outcome};

fn plan(toml_text: &str) -> massmuscle::config::SimulationPlan {
    SimulationConfig::from_toml_str(toml_text)
        .unwrap()
        .resolve()
        .unwrap()
}

fn run(toml_text: &str, record: bool) -> Outcome {
    simulate(&plan(toml_text), record).unwrap()
}

fn work_loop(o: &Outcome) -> &massmuscle::protocol::WorkLoopMetrics {
    match &o.metrics {
        Metrics::WorkLoop(w) => w,
        other => panic!("not a work loop: {other:?}"),
    }
}

fn isometric(o: &Outcome) -> &massmuscle::protocol::IsometricMetrics {
    match &o.metrics {
        Metrics::Isometric(i) => i,
        other => panic!("not isometric: {other:?}"),
    }
}

/// The source group's cyclic protocol (docs/model.md 11).
const CYCLIC: &str =
    "masses = 8\nprotocol = \"sinusoid\"\nstrain-amplitude = 0.05\nfrequency = 2\n\
    excitation = \"bursts\"\nburst-frequency = 2\nduty = 0.55\nexcitation-on = 0.08125\n";

/// Near the end of an isometric contraction through a tendon every segment
/// approaches rest from one side, inside Fv's kink band. The Newton matrix's
/// mean kink slope is 2x off for such a segment, simplified Newton then
/// contracts at 0.5 at any step size, and the step control used to lock
/// into steps of 1e-8 s: at N = 512, rtol 2e-9 more than 20 000 steps
/// (3449 Newton failures at t = 0.229 s), and at N = 256, rtol 1e-7 (with
/// the first step's tenfold cut) more than a million. The one-sided slopes
/// a Newton failure lets the chain choose (`Chain::refine_kink_slopes`)
/// take both through in a few hundred steps.
#[test]
fn the_slow_end_of_an_isometric_contraction_with_a_tendon_takes_no_tiny_steps() {
    for (masses, rtol) in [(512, 2e-9), (256, 1e-7)] {
        let text = format!(
            "fibre = \"fast\"\nmasses = {masses}\nprotocol = \"isometric\"\ntendon-slack = 1\n\
             excitation = \"step\"\nexcitation-max = 1\nt-end = 0.3\nrtol = {rtol:e}\n\
             atol = {:e}\nmax-steps = 5000\n",
            rtol / 100.0
        );
        let o = run(&text, false);
        println!("N = {masses}, rtol {rtol:e}: {:?}", o.stats);
        assert!(
            o.stats.steps < 1500,
            "N = {masses}, rtol {rtol:e}: {} steps ({} Newton failures)",
            o.stats.steps,
            o.stats.newton_failures
        );
    }
}

/// The first velocity peak of a slow muscle (activation 0.7, scale 2)
/// prestretched 0.42 is shallow and early (0.61 ms): at the default rtol a
/// step carried the free end's acceleration across zero and back, and the
/// run reported a later, deeper minimum (2.45 ms) until the event loop
/// checked inside steps. The peak is the one a run at rtol 1e-12 finds,
/// from rtol 1e-7 to 1e-9 (at 1e-6 the run still reports the later one:
/// the first is too shallow for that tolerance).
#[test]
fn a_shallow_first_velocity_peak_inside_one_step_is_found() {
    let base = "fibre = \"slow\"\nactivation = 0.7\nscale = 2\nprotocol = \"prestretch\"\nprestretch = 0.42\n";
    let peak = |extra: &str| {
        let o = run(&format!("{base}{extra}"), false);
        match o.metrics {
            Metrics::Shortening(m) => (m.t_peak, m.length_at_peak),
            other => panic!("{other:?}"),
        }
    };
    let (t_ref, l_ref) = peak("rtol = 1e-12\natol = 1e-14\n");
    assert!(
        (t_ref - 6.0565e-4).abs() < 1e-7,
        "reference peak at {t_ref}"
    );
    for (rtol, atol) in [(1e-7, 1e-9), (1e-8, 1e-10), (1e-9, 1e-11)] {
        let (t, l) = peak(&format!("rtol = {rtol:e}\natol = {atol:e}\n"));
        assert!(
            (t - t_ref).abs() < 1e-3 * t_ref && (l - l_ref).abs() < 1e-3,
            "rtol {rtol:e}: peak at {t} s, L/L0 {l}, against {t_ref} s, {l_ref}"
        );
    }
}

#[test]
fn isometric_uniform_chain_does_not_move_and_holds_the_static_force() {
    for (e0, q) in [(0.0, 1.0), (0.1, 0.4), (-0.15, 0.7)] {
        let text = format!(
            "masses = 6\nprotocol = \"isometric\"\nstrain-offset = {e0}\nactivation = {q}\nt-end = 0.05\n"
        );
        let p = plan(&text);
        let o = simulate(&p, true).unwrap();
        let m = &p.muscle;
        let expect =
            m.max_isometric_force() * (q * m.active_curve.value(e0) + m.passive_curve.value(e0));
        let chain = chain_of(&p);
        let traj = o.trajectory.as_ref().unwrap();
        for k in 0..traj.len() {
            let (t, y) = (traj.t[k], traj.state(k));
            chain.enter_piece(t);
            let f = chain.end_force(t, y);
            assert!((f / expect - 1.0).abs() < 1e-12, "e0 {e0}: {f} vs {expect}");
            for p in 0..chain.moving() {
                assert!(
                    y[2 * p + 1].abs() < 1e-12 * chain.l0,
                    "v moved: {}",
                    y[2 * p + 1]
                );
            }
        }
        let i = isometric(&o);
        assert!((i.peak_end_force_n / expect - 1.0).abs() < 1e-12);
        assert_eq!(i.force_rise_time_50_s, None, "a constant force has no rise");
    }
}

#[test]
fn energy_balances_over_whole_cycles_with_and_without_a_tendon() {
    for extra in [
        "",
        "tendon-slack = 1\n",
        "damping = 0.2\nadded-mass = 0.85\n",
    ] {
        let o = run(&format!("{CYCLIC}{extra}"), true);
        let e = o.energy.unwrap();
        let scale = e.work_active.abs().max(e.work_passive.abs());
        assert!(e.residual.abs() < 1e-6 * scale, "{extra:?}: residual {e:?}");
        // The muscle's work on the driven point: the load term, less what
        // the tendon stores.
        let chain = chain_of(&o.plan);
        let traj = o.trajectory.as_ref().unwrap();
        let last = traj.len() - 1;
        chain.enter_piece(0.0);
        let e0 = chain.tendon_energy(0.0, traj.state(0));
        chain.enter_piece(traj.t[last]);
        let stored = chain.tendon_energy(traj.t[last], traj.state(last)) - e0;
        let w = o.energetics.unwrap().work_j;
        assert!(
            (w - (-e.work_load - stored)).abs() < 1e-7 * scale,
            "{extra:?}: W {w} vs {} - {stored}",
            -e.work_load
        );
        // Cycles sum to the whole run (three whole cycles).
        let sum: f64 = work_loop(&o).work_per_cycle_j.iter().sum();
        assert!((sum - w).abs() < 1e-12 * scale, "{sum} vs {w}");
    }
}

#[test]
fn net_work_of_a_cycle_is_the_signed_area_of_its_loop() {
    let p = plan(&format!(
        "{CYCLIC}excitation-max = 1\ncycles = 2\nrtol = 1e-10\n"
    ));
    let o = simulate(&p, true).unwrap();
    let chain = chain_of(&p);
    let traj = o.trajectory.as_ref().unwrap();
    // -closed integral of F_end dx_point by the trapezoidal rule on the
    // samples of the second cycle: the area enclosed in the force-length plane.
    let mut area = 0.0;
    for k in 1..traj.len() {
        let (ta, tb) = (traj.t[k - 1], traj.t[k]);
        if ta < 0.5 - 1e-12 {
            continue;
        }
        chain.enter_piece(ta);
        let (fa, fb) = (
            chain.end_force(ta, traj.state(k - 1)),
            chain.end_force(tb, traj.state(k)),
        );
        let dx = chain.driven_point(tb).0 - chain.driven_point(ta).0;
        area -= 0.5 * (fa + fb) * dx;
    }
    let w = work_loop(&o).work_per_cycle_j[1];
    assert!(w > 0.0, "an active work loop does positive work: {w}");
    assert!((area / w - 1.0).abs() < 2e-3, "area {area} vs W {w}");
}

#[test]
fn a_passive_damped_chain_only_absorbs() {
    let o = run(
        "masses = 6\nprotocol = \"sinusoid\"\nfrequency = 4\ncycles = 3\n\
         excitation = \"step\"\nexcitation-max = 0\ndamping = 0.1\n",
        false,
    );
    let w = work_loop(&o);
    assert_eq!(w.work_per_cycle_j.len(), 3);
    assert!(w.work_per_cycle_j.iter().all(|&x| x < 0.0), "{w:?}");
    // Nothing active, so no metabolic energy.
    assert!(w.metabolic_energy_per_cycle_j.iter().all(|&e| e == 0.0));
}

/// The massless Hill model driven the same way: every segment at the
/// driven strain e(t), F = F0 (a Fa(e) Fv(e') + Fp(e)), W = -int F L0 e' dt,
/// with Zajac's a(t), integrated by the classical RK4 on a fine grid.
fn massless_work_per_cycle(p: &massmuscle::config::SimulationPlan) -> Vec<f64> {
    let m = &p.muscle;
    let d = m.drive.as_ref().unwrap();
    let fv = m.force_velocity();
    let (l0, f0) = (m.optimal_length, m.max_isometric_force());
    let (amp, f) = (0.05, 2.0);
    let w = 2.0 * std::f64::consts::PI * f;
    let power = |t: f64, a: f64| {
        let (e, de) = (amp * (w * t).sin(), amp * w * (w * t).cos());
        let force = f0 * (a * m.active_curve.value(e) * fv.value(de) + m.passive_curve.value(e));
        -force * l0 * de
    };
    let steps_per_cycle = 200_000;
    let h = 1.0 / f / steps_per_cycle as f64;
    let (mut a, mut work, mut out) = (d.initial, 0.0, vec![]);
    for k in 0..3 * steps_per_cycle {
        let t = k as f64 * h;
        // u is piecewise constant and the grid holds its edges as nodes
        // (they fall on multiples of h): RK4 on each piece.
        let u = d.excitation.value(t + 0.5 * h);
        let da = |a: f64| d.rate(u, a);
        let k1 = da(a);
        let k2 = da(a + 0.5 * h * k1);
        let k3 = da(a + 0.5 * h * k2);
        let k4 = da(a + h * k3);
        let (a_mid, a_end) = (
            a + 0.5 * h * (k1 + k2) / 2.0,
            a + h * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0,
        );
        work += h / 6.0 * (power(t, a) + 4.0 * power(t + 0.5 * h, a_mid) + power(t + h, a_end));
        a = a_end;
        if (k + 1) % steps_per_cycle == 0 {
            out.push(work);
            work = 0.0;
        }
    }
    out
}

#[test]
fn the_massless_limit_is_the_massless_hill_model_driven_the_same_way() {
    let mut errors = vec![];
    for scale in [0.1, 0.01] {
        // Onset on the grid of the reference (a multiple of 1/400000 s).
        let cyclic = CYCLIC.replace("0.08125", "0.08");
        let p = plan(&format!("{cyclic}scale = {scale}\nrtol = 1e-10\n"));
        let o = simulate(&p, false).unwrap();
        let ours = &work_loop(&o).work_per_cycle_j;
        let reference = massless_work_per_cycle(&p);
        let err = ours
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a / b - 1.0).abs())
            .fold(0.0, f64::max);
        println!("scale {scale}: {ours:?} vs massless {reference:?}: {err:.2e}");
        errors.push(err);
    }
    assert!(errors[1] < errors[0], "{errors:?}");
    assert!(errors[1] < 1e-3, "{errors:?}");
}

#[test]
fn a_very_stiff_tendon_tends_to_the_fixed_end() {
    let base = "masses = 8\nprotocol = \"isometric\"\nexcitation = \"step\"\nexcitation-max = 1\nt-end = 0.2\n";
    let fixed = *isometric(&run(base, false));
    let mut errors = vec![];
    for strain in [1e-2, 1e-3, 1e-4] {
        let o = run(
            &format!("{base}tendon-slack = 1\ntendon-strain-at-f0 = {strain}\n"),
            false,
        );
        let i = isometric(&o);
        let err = (i.force_rise_time_50_s.unwrap() / fixed.force_rise_time_50_s.unwrap() - 1.0)
            .abs()
            .max((i.peak_end_force_n / fixed.peak_end_force_n - 1.0).abs());
        errors.push(err);
    }
    println!("stiff tendon vs fixed end: {errors:?}");
    assert!(errors[0] > errors[1] && errors[1] > errors[2], "{errors:?}");
    assert!(errors[2] < 1e-2, "{errors:?}");
}

#[test]
fn a_tendon_under_a_constant_load_changes_nothing_in_the_muscle() {
    let base = "scale = 5\nactivation = 0.4\n";
    let without = run(base, false);
    let with = run(&format!("{base}tendon-slack = 2\n"), false);
    assert_eq!(with.metrics, without.metrics);
    assert_eq!(with.y_final, without.y_final);
}

#[test]
fn work_loop_cycles_burst_edges_and_ramp_start_are_step_ends() {
    let o = run(&format!("{CYCLIC}excitation-max = 0.6\n"), true);
    let t = &o.trajectory.as_ref().unwrap().t;
    for edge in [0.08125, 0.08125 + 0.275, 0.5, 0.58125, 1.0, 1.5] {
        assert!(t.contains(&edge), "no step ends at {edge}");
    }
    let o = run(
        "masses = 5\nprotocol = \"ramp\"\nramp-rate = -1\nramp-start = 0.01\nt-end = 0.1\n",
        true,
    );
    let t = &o.trajectory.as_ref().unwrap().t;
    assert!(t.contains(&0.01));
    // Shortening against the active muscle: positive work.
    assert!(o.energetics.unwrap().work_j > 0.0);
}

#[test]
fn strain_table_follows_its_rows() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.csv");
    std::fs::write(&file, "time_s,strain\n0,0\n0.02,0.05\n0.05,-0.05\n").unwrap();
    let p = plan(&format!(
        "masses = 5\nprotocol = \"strain-table\"\nstrain-file = \"{}\"\n",
        file.display()
    ));
    assert_eq!(p.stop.t_end, Some(0.05), "t-end defaults to the last row");
    let o = simulate(&p, true).unwrap();
    let chain = chain_of(&p);
    let traj = o.trajectory.as_ref().unwrap();
    for &edge in &[0.02, 0.05] {
        let k = traj
            .t
            .iter()
            .position(|&t| t == edge)
            .expect("a step end at every row");
        let expect = if edge == 0.02 { 0.05 } else { -0.05 };
        let l0 = p.muscle.optimal_length;
        chain.enter_piece(edge);
        assert!((chain.muscle_length(edge, traj.state(k)) / l0 - (1.0 + expect)).abs() < 1e-14);
    }
    assert!(matches!(o.metrics, Metrics::LengthControl(_)));
    // Quadratures: metabolic energy only grows.
    let e: Vec<f64> = (0..traj.len())
        .map(|k| traj.quadratures_at(k)[work::METABOLIC])
        .collect();
    assert!(e.windows(2).all(|w| w[1] >= w[0]));
}

#[test]
fn bad_length_control_input_names_its_key() {
    for (text, key) in [
        ("protocol = \"sinusoid\"\n", "frequency"),
        ("protocol = \"isometric\"\n", "t-end"),
        ("protocol = \"ramp\"\nt-end = 0.1\n", "ramp-rate"),
        (
            "protocol = \"ramp\"\nramp-rate = -20\nt-end = 0.1\n",
            "ramp-rate",
        ),
        (
            "protocol = \"isometric\"\nt-end = 0.1\nmasses = 2\n",
            "masses",
        ),
        (
            "protocol = \"isometric\"\nt-end = 0.1\ntendon-slack = -1\n",
            "tendon-slack",
        ),
        ("tendon-strain-at-f0 = 0.05\n", "tendon-strain-at-f0"),
        (
            "protocol = \"sinusoid\"\nfrequency = 2\nphase = 1e6\n",
            "phase",
        ),
        (
            "protocol = \"ramp\"\nramp-rate = -1\nramp-start = -0.1\nt-end = 0.1\n",
            "ramp-start",
        ),
        (
            "protocol = \"isometric\"\nt-end = 0.1\nramp-start = 0.1\n",
            "ramp-start",
        ),
        (
            "protocol = \"isometric\"\nt-end = 0.1\ntendon-slack = 1\ntendon-strain-at-f0 = 2\n",
            "tendon-strain-at-f0",
        ),
        (
            "protocol = \"sinusoid\"\nfrequency = 2\nstrain-amplitude = 0.7\n",
            "strain-amplitude",
        ),
        (
            "protocol = \"sinusoid\"\nfrequency = 2\ncycles = 0\n",
            "cycles",
        ),
        (
            "protocol = \"isometric\"\nt-end = 0.1\nfrequency = 2\n",
            "frequency",
        ),
        ("frequency = 2\n", "frequency"),
        ("protocol = \"strain-table\"\n", "strain-file"),
        (
            "protocol = \"strain-table\"\nstrain-file = \"/nonexistent.csv\"\n",
            "strain-file",
        ),
        (
            "protocol = \"isometric\"\nt-end = 0.1\nstrain-offset = -0.9\n",
            "strain-offset",
        ),
        (
            "protocol = \"isometric\"\nt-end = 0.1\nstrain-limit = -0.3\n",
            "strain-limit",
        ),
        (
            "protocol = \"sinusoid\"\nfrequency = 2\nprestretch = 0.1\n",
            "prestretch",
        ),
    ] {
        let err = SimulationConfig::from_toml_str(text)
            .and_then(|c| c.resolve())
            .expect_err(text);
        assert_eq!(err.field, key, "{text}: {err}");
    }
    let dir = tempfile::tempdir().unwrap();
    for (rows, why) in [
        ("time_s,strain\n0.1,0\n0.2,0.1\n", "t = 0"),
        ("time_s,strain\n0,0\n0.1,-0.8\n", "[-0.5, 1]"),
        ("time_s,strain\n0,0\n0.1,0.1\n0.05,0\n", "increasing"),
    ] {
        let file = dir.path().join("bad.csv");
        std::fs::write(&file, rows).unwrap();
        let err = SimulationConfig::from_toml_str(&format!(
            "protocol = \"strain-table\"\nstrain-file = \"{}\"\n",
            file.display()
        ))
        .and_then(|c| c.resolve())
        .unwrap_err();
        assert_eq!(err.field, "strain-file");
        assert!(err.to_string().contains(why), "{err}");
    }
}

#[test]
fn force_velocity_fit_recovers_the_fibre_at_vanishing_mass() {
    use massmuscle::study::force_velocity::{force_velocity_curve, DEFAULT_LOADS};
    for (fibre, q, e0, k) in [("fast", 1.0, -10.0, 0.29), ("slow", 0.2, -5.0, 0.18)] {
        let p = plan(&format!(
            "scale = 0.01\nfibre = \"{fibre}\"\nactivation = {q}\n"
        ));
        let loads: Vec<f64> = DEFAULT_LOADS.iter().map(|l| l * q).collect();
        let curve = force_velocity_curve(&p, &loads, Some(2), None).unwrap();
        let fit = curve.fit.unwrap();
        println!("{fibre} q={q}: {fit:?}");
        assert!((fit.epsdot0 / e0 - 1.0).abs() < 1e-3, "{fit:?}");
        assert!((fit.curvature / k - 1.0).abs() < 1e-3, "{fit:?}");
        // A heavy, weakly activated muscle's apparent curve is slower.
        let heavy = plan(&format!(
            "scale = 25\nfibre = \"{fibre}\"\nactivation = {q}\n"
        ));
        let slow = force_velocity_curve(&heavy, &loads, Some(2), None)
            .unwrap()
            .fit
            .unwrap();
        assert!(slow.epsdot0.abs() < fit.epsdot0.abs(), "{slow:?}");
    }
    let bad = plan("protocol = \"isometric\"\nt-end = 0.1\n");
    assert!(force_velocity_curve(&bad, &[0.1], None, None).is_err());
}

/// Under length control the works are under error control, so the work
/// per cycle follows rtol: at N = 64, one cycle of the cyclic protocol,
/// rtol 1e-8 and 1e-9 agree with rtol 1e-11 to within 2 rtol (measured
/// 0.17 and 0.46 rtol; with the works riding along, 2.4 and 11.4 rtol).
#[test]
fn the_work_per_cycle_follows_rtol() {
    let base =
        format!("{CYCLIC}fibre = \"fast\"\ncycles = 1\nmasses = 64\n").replace("masses = 8\n", "");
    let work = |rtol: f64| {
        let o = run(
            &format!("{base}rtol = {rtol:e}\natol = {:e}\n", rtol * 1e-2),
            false,
        );
        work_loop(&o).work_per_cycle_j[0]
    };
    let reference = work(1e-11);
    for rtol in [1e-8, 1e-9] {
        let err = (work(rtol) / reference - 1.0).abs();
        println!("rtol {rtol:e}: work per cycle off by {err:.2e}");
        assert!(err < 2.0 * rtol, "rtol {rtol:e}: {err:e}");
    }
}

/// Rise times are located on the dense output and then polished on the
/// state landed on: at rtol 1e-9 within 3e-9 (relative) of rtol 1e-12
/// (measured 1e-9 and 1.4e-10 for the 50 % and 90 % times; from the dense
/// output alone 1.2e-9 and 6.4e-9).
#[test]
fn rise_times_are_polished_on_the_landed_state() {
    let base = "fibre = \"fast\"\nmasses = 16\nprotocol = \"isometric\"\ntendon-slack = 1\n\
                excitation = \"step\"\nexcitation-max = 1\nt-end = 0.3\n";
    let at = |rtol: f64| {
        let o = run(
            &format!("{base}rtol = {rtol:e}\natol = {:e}\n", rtol * 1e-2),
            false,
        );
        *isometric(&o)
    };
    let (coarse, fine) = (at(1e-9), at(1e-12));
    for (a, b) in [
        (coarse.force_rise_time_50_s, fine.force_rise_time_50_s),
        (coarse.force_rise_time_90_s, fine.force_rise_time_90_s),
    ] {
        let err = (a.unwrap() / b.unwrap() - 1.0).abs();
        println!("rise time off by {err:.2e}");
        assert!(err < 3e-9, "{err:e}");
    }
}

/// The work per cycle of a work loop at `f` Hz whose bursts (`duty`, at the
/// loop's frequency) start at `onset`.
fn bursts_work(f: f64, duty: f64, onset: f64) -> Result<Vec<f64>, massmuscle::Error> {
    let text = format!(
        "fibre = \"fast\"\nmasses = 8\nprotocol = \"sinusoid\"\nfrequency = {f}\ncycles = 3\n\
         excitation = \"bursts\"\nburst-frequency = {f}\nduty = {duty}\nexcitation-on = {onset}\n\
         excitation-max = 1\n"
    );
    let o = simulate(&plan(&text), false)?;
    Ok(work_loop(&o).work_per_cycle_j.clone())
}

/// Issue 23, item 4: a burst edge within rounding of a cycle end (0.15 +
/// 0.55 / 3 against 1 / 3) failed with "step size too small". Every point
/// of a frequency x duty x onset grid runs, and where edges coincide the
/// result is continuous with an onset a nanosecond later.
#[test]
fn coinciding_breakpoints_of_a_phase_duty_onset_grid_all_run() {
    let mut coinciding = 0;
    for f in [3.0, 7.0] {
        for duty in [0.1, 0.2, 0.3, 0.4, 0.45, 0.55, 0.6, 0.7, 0.9] {
            for j in 0..7 {
                let onset = j as f64 * 0.05;
                let work = bursts_work(f, duty, onset)
                    .unwrap_or_else(|e| panic!("f {f} duty {duty} onset {onset}: {e}"));
                assert_eq!(work.len(), 3);
                // Does a burst edge fall within 1e-12 of a cycle end?
                let edges =
                    (0..=3 * 7).flat_map(|k| [onset + k as f64 / f, onset + (k as f64 + duty) / f]);
                let near = edges.into_iter().any(|e| {
                    (1..=3).any(|c| {
                        let end = c as f64 / f;
                        e != end && (e - end).abs() < 1e-12
                    })
                });
                if near {
                    coinciding += 1;
                    let shifted = bursts_work(f, duty, onset + 1e-9).unwrap();
                    for (a, b) in work.iter().zip(&shifted) {
                        assert!(
                            (a - b).abs() <= 1e-5 * b.abs(),
                            "f {f} duty {duty} onset {onset}: {work:?} vs {shifted:?}"
                        );
                    }
                }
            }
        }
    }
    assert!(coinciding > 0, "the grid holds no coinciding edge");
}

/// Issue 23, item 4: a strain-table row at 0.30000000000000004 and an
/// excitation onset at 0.3 are one breakpoint.
#[test]
fn a_strain_table_row_and_an_excitation_edge_a_rounding_apart_run() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("s.csv");
    let row = 0.1 + 0.2;
    assert_ne!(row, 0.3);
    std::fs::write(&file, format!("time_s,strain\n0,0\n{row:?},0.01\n0.6,0\n")).unwrap();
    let text = format!(
        "masses = 8\nprotocol = \"strain-table\"\nstrain-file = \"{}\"\nexcitation = \"step\"\n",
        file.display()
    );
    let o = simulate(&plan(&format!("{text}excitation-on = 0.3\n")), false).unwrap();
    let later = simulate(
        &plan(&format!("{text}excitation-on = 0.300000001\n")),
        false,
    )
    .unwrap();
    let (a, b) = (
        o.energetics.unwrap().work_j,
        later.energetics.unwrap().work_j,
    );
    assert!((a - b).abs() <= 1e-5 * b.abs(), "{a} vs {b}");
}

/// Issue 23, item 5: the work loop with N = 1024 and 4096 failed at t = 0
/// ("step size 0 too small": the starting-step probe over the whole first
/// piece overflowed). With a step limit, both now get past t = 0 and stop
/// for the step limit instead (a whole run at N = 1024 takes 80k steps).
#[test]
fn the_work_loop_starts_at_n_1024_and_4096() {
    for n in [1024, 4096] {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../examples/work_loop.toml"
        ))
        .unwrap();
        let p =
            plan(&format!("{text}\nmasses = {n}\nmax-steps = 30\n").replace("masses = 8\n", ""));
        assert_eq!(p.muscle.masses, n);
        let e = simulate(&p, false).unwrap_err().to_string();
        assert!(e.contains("more than 30 steps"), "N = {n}: {e}");
    }
}

/// The whole work loop at N = 1024 (about 80 s in release on one core).
#[test]
#[ignore = "about 80 s in release: run by hand (scripts/test skips *_by_hand)"]
fn the_work_loop_runs_at_n_1024_by_hand() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../examples/work_loop.toml"
    ))
    .unwrap();
    let p = plan(&text.replace("masses = 8\n", "masses = 1024\n"));
    let o = simulate(&p, false).unwrap();
    assert_eq!(work_loop(&o).work_per_cycle_j.len(), 3);
}

/// The header of a CSV text: its first line that is not a `#` comment.
fn csv_header(text: &str) -> Vec<String> {
    let line = text.lines().find(|l| !l.starts_with('#')).unwrap();
    line.split(',').map(str::to_string).collect()
}

fn assert_unique(what: &str, header: &[String]) {
    let mut seen = std::collections::BTreeSet::new();
    for name in header {
        assert!(
            seen.insert(name),
            "{what}: column {name:?} twice in {header:?}"
        );
    }
}

/// Issue 23, item 1: a swept key and a metric shared the column `cycles`
/// (and `prestretch`), so pandas read `cycles.1` and the Python table
/// kept one of the two. Every protocol's sweep table and run time series
/// has unique column names, and no metric column is named like an input
/// key (the Python table holds the fixed keys as columns too).
#[test]
fn no_table_of_any_protocol_has_a_duplicate_or_an_input_named_column() {
    use massmuscle::protocol::MetricKind;
    let inputs: std::collections::BTreeSet<String> = massmuscle::config::KEYS
        .iter()
        .flat_map(|k| [k.name.to_string(), k.python_name()])
        .collect();
    for kind in [
        MetricKind::Shortening,
        MetricKind::WorkLoop,
        MetricKind::Isometric,
        MetricKind::LengthControl,
    ] {
        for c in kind.columns() {
            assert!(
                !inputs.contains(c.name),
                "{kind:?}: metric column {:?} is an input key",
                c.name
            );
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let table_file = dir.path().join("s.csv");
    std::fs::write(&table_file, "time_s,strain\n0,0\n0.01,0.02\n").unwrap();
    let protocols = [
        "protocol = \"isotonic\"\nt-end = 2e-3\n".to_string(),
        "protocol = \"prestretch\"\nprestretch = [0.05, 0.1]\n".to_string(),
        "protocol = \"isometric\"\nt-end = 2e-3\n".to_string(),
        "protocol = \"sinusoid\"\nfrequency = 50\ncycles = [1, 2]\n".to_string(),
        "protocol = \"ramp\"\nramp-rate = -1\nt-end = 2e-3\n".to_string(),
        format!(
            "protocol = \"strain-table\"\nstrain-file = \"{}\"\n",
            table_file.display()
        ),
    ];
    let opts = massmuscle::study::SweepOptions {
        jobs: Some(1),
        ..Default::default()
    };
    for (k, text) in protocols.iter().enumerate() {
        let text = format!("masses = [4, 5]\n{text}");
        let spec = massmuscle::study::SweepSpec::parse(&text).unwrap();
        let out = dir.path().join(format!("sweep{k}"));
        let report = massmuscle::study::run_sweep(&spec, &text, &out, &opts, &|_, _| {}).unwrap();
        let header = csv_header(&std::fs::read_to_string(&report.table).unwrap());
        assert_unique(&text, &header);
        // And the run folder's time series of the same protocol.
        let o = simulate(&spec.points[0].plan, true).unwrap();
        let run = dir.path().join(format!("run{k}"));
        massmuscle::output::write_run_folder(&run, &o, 0.0).unwrap();
        for file in ["timeseries.csv", "segments.csv"] {
            let header = csv_header(&std::fs::read_to_string(run.join(file)).unwrap());
            assert_unique(file, &header);
        }
    }
}

/// Issue 23, item 2: a table's columns are read by their header's names
/// (a swapped header drove the run by the wrong signal); an unknown or
/// missing column is refused naming the file, line and column.
#[test]
fn table_columns_are_read_by_name_and_unknown_headers_refused() {
    let dir = tempfile::tempdir().unwrap();
    let rows = [(0.0, 0.0), (0.01, 1.0), (0.02, 1.0)];
    let write = |name: &str, header: &str, swapped: bool| {
        let mut text = format!("# a comment\n{header}\n");
        for (t, u) in rows {
            text.push_str(&if swapped {
                format!("{u},{t}\n")
            } else {
                format!("{t},{u}\n")
            });
        }
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let run_with = |file: &std::path::Path| {
        let text = format!(
            "masses = 4\nexcitation = \"table\"\nexcitation-file = \"{}\"\nt-end = 0.02\n",
            file.display()
        );
        SimulationConfig::from_toml_str(&text).unwrap().resolve()
    };
    let plain = run_with(&write("plain.csv", "time_s,excitation", false)).unwrap();
    let swapped = run_with(&write("swapped.csv", "excitation,time_s", true)).unwrap();
    assert_eq!(plain.muscle.drive, swapped.muscle.drive);
    let o = simulate(&swapped, false).unwrap();
    assert!(o.energetics.is_some());
    for (name, header, needle) in [
        ("wrong.csv", "strain,time_s", "column 1"),
        ("foo.csv", "foo,bar", "column 1"),
        ("half.csv", "time_s,u", "column 2"),
        ("three.csv", "time_s,excitation,x", "two columns"),
    ] {
        let e = run_with(&write(name, header, false)).unwrap_err();
        let text = e.to_string();
        assert_eq!(e.field, "excitation-file");
        assert!(
            text.contains(name) && text.contains("line 2") && text.contains(needle),
            "{text}"
        );
    }
}

/// Issues 16 and 26: the work estimate against measured wall times of a
/// few runs, within generous factors (no tight timing: the machine may be
/// loaded). An estimate 20 times too low lets hours-long runs start (the
/// issue saw 0.8 s estimated for a run past 15 minutes); one 2000 times
/// too high would refuse ordinary runs.
#[test]
fn the_work_estimate_follows_measured_times_within_generous_factors() {
    use massmuscle::study::limits::estimate_seconds;
    let cases = [
        "masses = 16\n".to_string(),
        "masses = 256\n".to_string(),
        "masses = 8\nprotocol = \"prestretch\"\n".to_string(),
        format!("{}masses = 32\n", CYCLIC.replace("masses = 8\n", "")),
        "masses = 8\nprotocol = \"sinusoid\"\nfrequency = 1000\ncycles = 20\n".to_string(),
        "masses = 24\nprotocol = \"sinusoid\"\nfrequency = 100\ncycles = 4\n".to_string(),
    ];
    for text in cases {
        let p = plan(&text);
        let start = std::time::Instant::now();
        simulate(&p, false).unwrap();
        let wall = start.elapsed().as_secs_f64();
        let est = estimate_seconds(&p);
        assert!(
            wall <= 20.0 * est + 0.05,
            "{text}: ran {wall:.3} s, estimated {est:.4} s"
        );
        assert!(
            est <= 2000.0 * wall + 1.0,
            "{text}: ran {wall:.3} s, estimated {est:.4} s"
        );
    }
}
