//! The mass map (issue 25 item 3) and the honest metrics (item 4; issue 23
//! item 21): the massless reference against the chain's density -> 0
//! limit, the penalty vanishing with Pi, a table row against the direct
//! simulation, an interrupted map resumed to the same table; null
//! efficiencies with their notes, and the simulation II flag.

use massmuscle::config::SimulationConfig;
use massmuscle::protocol::massless::massless_work_loop;
use massmuscle::protocol::{simulate, Metrics, Outcome};
use massmuscle::solve::Cancel;
use massmuscle::study::massmap::{
    group_spec, optimal_timing, run_massmap_grid, MassMapGrid, Timing,
};
use massmuscle::study::SweepOptions;

fn run(text: &str) -> Outcome {
    let plan = SimulationConfig::from_toml_str(text)
        .unwrap()
        .resolve()
        .unwrap();
    simulate(&plan, false).unwrap()
}

fn last_work(o: &Outcome) -> f64 {
    match &o.metrics {
        Metrics::WorkLoop(w) => *w.work_per_cycle_j.last().unwrap(),
        other => panic!("not a work loop: {other:?}"),
    }
}

/// An elephant-sized work loop at 5 Hz, u_max 0.2, at the timing the mass
/// map uses: mass costs it a good share of its work.
fn heavy_loop() -> String {
    let timing = optimal_timing(8, 0.05, 0.2, 5.0).unwrap();
    group_spec(8, &[25.0], 0.05, 0.2, 5.0, &timing).replace("scale = [25]", "scale = 25")
}

/// The massless work (a quadrature, no ODE) is the limit of the chain's
/// work as its density goes to 0 (Pi -> 0 at fixed F0 and L0): the gap
/// shrinks by at least 10x per 100x less density, down to 1e-6 relative,
/// and the penalty 1 - W / W(massless) goes to 0 with it.
#[test]
fn the_massless_reference_is_the_density_to_zero_limit_and_the_penalty_vanishes() {
    let heavy = heavy_loop();
    let plan = SimulationConfig::from_toml_str(&heavy)
        .unwrap()
        .resolve()
        .unwrap();
    let reference = *massless_work_loop(&plan)
        .unwrap()
        .work_per_cycle_j
        .last()
        .unwrap();
    assert!(reference > 0.0, "{reference}");
    let mut previous = f64::INFINITY;
    let mut penalties = vec![];
    // At rtol 1e-11 (atol 1e-2 rtol, as by default): the lightest chain's penalty, 2.3e-9
    // (2.8e-9 at rtol 1e-10, 2.4e-9 at 1e-12), is below the work's
    // integration error at the default 1e-8, which moved it between -7e-9
    // and 1.2e-8 as roundoff-level solver changes sent the step control
    // down other paths.
    for density in [1060.0, 10.6, 0.106] {
        let o = run(&format!(
            "{heavy}density = {density}\nrtol = 1e-11\natol = 1e-13\n"
        ));
        let penalty = 1.0 - last_work(&o) / reference;
        println!(
            "density {density:e}: Pi {:.3e}, penalty {penalty:.3e}",
            o.plan.muscle.inertia_number()
        );
        assert!(
            penalty.abs() < 0.1 * previous,
            "{penalty:e} after {previous:e}"
        );
        previous = penalty.abs();
        penalties.push(penalty);
    }
    // The nominal density costs this muscle a good share of its work (so
    // the comparison above can fail), the lightest almost none.
    assert!(penalties[0] > 0.05, "{penalties:?}");
    assert!(penalties[2].abs() < 1e-8, "{penalties:?}");
    // At the lowest density the chain allows (Pi 6e-4) the stiff solve's
    // own error (rtol 1e-8) is what is left.
    let o = run(&format!("{heavy}density = 1.06e-3\n"));
    assert!((1.0 - last_work(&o) / reference).abs() < 1e-6);
}

/// The massless reference refuses what it does not model.
#[test]
fn the_massless_reference_names_what_it_cannot_do() {
    for (extra, key) in [
        ("tendon-slack = 1\n", "tendon-slack"),
        ("added-mass = 0.5\n", "added-mass"),
    ] {
        let plan = SimulationConfig::from_toml_str(&format!("{}{extra}", heavy_loop()))
            .unwrap()
            .resolve()
            .unwrap();
        let e = massless_work_loop(&plan).unwrap_err();
        assert_eq!(e.field, key, "{e}");
    }
    let plan = SimulationConfig::default().resolve().unwrap();
    assert_eq!(massless_work_loop(&plan).unwrap_err().field, "protocol");
}

fn small_grid() -> MassMapGrid {
    MassMapGrid {
        frequencies: vec![2.0, 8.0],
        scales: vec![1.0, 25.0],
        levels: vec![0.2],
        amplitudes: vec![0.05],
        activations: vec![0.3, 1.0],
    }
}

fn opts(cancel: Option<Cancel>) -> SweepOptions {
    SweepOptions {
        jobs: Some(2),
        cancel,
        ..Default::default()
    }
}

/// A row of the table is the direct simulation of its point (the same
/// bits), and its massless work the quadrature of the same plan; the
/// timing maximises the massless work over its grid.
#[test]
fn a_row_of_the_map_is_the_direct_simulation() {
    let dir = tempfile::tempdir().unwrap();
    let study = run_massmap_grid(dir.path(), 8, &small_grid(), &opts(None), &|_, _, _| {}).unwrap();
    assert_eq!(study.rows.len(), 4);
    let row = study
        .rows
        .iter()
        .find(|r| r.frequency == 8.0 && r.scale == 25.0)
        .unwrap();
    let timing: Timing = optimal_timing(8, 0.05, 0.2, 8.0).unwrap();
    assert_eq!(row.timing, timing);
    let text =
        group_spec(8, &[25.0], 0.05, 0.2, 8.0, &timing).replace("scale = [25]", "scale = 25");
    let o = run(&text);
    assert_eq!(row.work_j, Some(last_work(&o)));
    let ml = massless_work_loop(&o.plan).unwrap();
    assert_eq!(row.massless_work_j, *ml.work_per_cycle_j.last().unwrap());
    assert_eq!(row.penalty, Some(1.0 - last_work(&o) / row.massless_work_j));
    assert!((row.steady_activation - 0.2 / 0.84).abs() < 1e-15);
    // No other timing of the search does better for the massless muscle
    // (a coarse check: the neighbours on the duty grid).
    for duty in [timing.duty - 0.05, timing.duty + 0.05] {
        let t = format!(
            "{}\nduty = {duty}\n",
            text.lines()
                .filter(|l| !l.starts_with("duty"))
                .collect::<Vec<_>>()
                .join("\n")
        );
        let plan = SimulationConfig::from_toml_str(&t)
            .unwrap()
            .resolve()
            .unwrap();
        let w = *massless_work_loop(&plan)
            .unwrap()
            .work_per_cycle_j
            .last()
            .unwrap();
        assert!(
            w <= row.massless_work_j,
            "duty {duty}: {w} > {}",
            row.massless_work_j
        );
    }
    let csv = std::fs::read_to_string(dir.path().join("massmap.csv")).unwrap();
    assert!(!csv.contains("NaN") && !csv.contains("inf"), "{csv}");
    assert_eq!(csv.lines().count(), 2 + 4);
    for name in [
        "mass_penalty.png",
        "mass_penalty.svg",
        "isotonic_penalty.png",
        "report.md",
    ] {
        assert!(dir.path().join(name).is_file(), "{name}");
    }
}

/// Interrupted after its first group, the map resumes to the table of an
/// uninterrupted run, computing only what was missing.
#[test]
fn the_map_resumes_to_the_same_table() {
    let whole = tempfile::tempdir().unwrap();
    let grid = small_grid();
    run_massmap_grid(whole.path(), 8, &grid, &opts(None), &|_, _, _| {}).unwrap();
    let expected = std::fs::read_to_string(whole.path().join("massmap.csv")).unwrap();

    let dir = tempfile::tempdir().unwrap();
    let cancel = Cancel::new();
    let flag = cancel.clone();
    let stopped = run_massmap_grid(
        dir.path(),
        8,
        &grid,
        &opts(Some(cancel)),
        &move |part, done, _| {
            if part == "work loops" && done == 1 {
                flag.cancel();
            }
        },
    );
    assert!(stopped.is_err(), "the cancelled map finished");
    assert!(!dir.path().join("massmap.csv").exists());
    let resumed = run_massmap_grid(dir.path(), 8, &grid, &opts(None), &|_, _, _| {}).unwrap();
    assert_eq!(resumed.resumed, 2, "the first group's two points");
    assert_eq!(resumed.computed, 2 + 4);
    let table = std::fs::read_to_string(dir.path().join("massmap.csv")).unwrap();
    assert_eq!(table, expected);
}

/// A loop that absorbs work has no efficiency (null, not a negative
/// number), and its notes say why; a loop that does positive work keeps
/// its efficiency.
#[test]
fn negative_work_loops_have_a_null_efficiency_and_a_note() {
    let base = "protocol = \"sinusoid\"\nfibre = \"fast\"\nmasses = 8\nstrain-amplitude = 0.05\n\
                cycles = 3\nexcitation = \"bursts\"\nexcitation-max = 1\n";
    // At 30 Hz the activation lags into lengthening: negative work.
    let o = run(&format!(
        "{base}frequency = 30\nburst-frequency = 30\nexcitation-on = 0.001\nduty = 0.5\n"
    ));
    let Metrics::WorkLoop(w) = &o.metrics else {
        panic!()
    };
    assert!(w.work_per_cycle_j.iter().all(|&x| x < 0.0), "{w:?}");
    assert!(w.efficiency_per_cycle.iter().all(Option::is_none), "{w:?}");
    assert!(o.energetics.unwrap().efficiency.is_none());
    let notes = o.notes();
    assert!(
        notes
            .iter()
            .any(|n| n.contains("net work negative in cycles 1, 2, 3")),
        "{notes:?}"
    );
    let summary = massmuscle::output::summary::summary_json(&o, 0.0);
    assert!(summary["efficiency"].is_null(), "{}", summary["efficiency"]);
    assert!(summary["efficiency_per_cycle"]
        .as_array()
        .unwrap()
        .iter()
        .all(serde_json::Value::is_null));
    assert_eq!(summary["notes"].as_array().unwrap().len(), notes.len());
    assert_eq!(
        summary["excitation"]["steady_activation_at_excitation_max"],
        1.0
    );
    // The source group's loop at 2 Hz does positive work, efficiently.
    let o = run(&format!(
        "{base}frequency = 2\nburst-frequency = 2\nexcitation-on = 0.08125\nduty = 0.55\n"
    ));
    let Metrics::WorkLoop(w) = &o.metrics else {
        panic!()
    };
    assert!(
        w.efficiency_per_cycle[2].is_some_and(|e| e > 0.0 && e < 1.0),
        "{w:?}"
    );
}

/// A ramp through a stretched tendon at load 0.99 gets its work from the
/// tendon's stored energy, not from the contractile elements: no
/// efficiency, and a note why.
#[test]
fn work_from_stored_elastic_energy_has_no_efficiency() {
    let o =
        run("protocol = \"ramp\"\nramp-rate = -1\nt-end = 0.2\ntendon-slack = 1\nload = 0.99\n");
    let e = o.energetics.unwrap();
    let b = o.energy.unwrap();
    assert!(
        e.work_j > 0.0 && b.work_active < 0.99 * e.work_j,
        "{e:?} {b:?}"
    );
    assert!(e.efficiency.is_none());
    assert!(
        o.notes()
            .iter()
            .any(|n| n.contains("stored elastic energy")),
        "{:?}",
        o.notes()
    );
    // Without the tendon the same ramp's work is the contractile elements'.
    let o = run("protocol = \"ramp\"\nramp-rate = -1\nt-end = 0.2\nactivation = 1\n");
    let e = o.energetics.unwrap();
    assert!(e.efficiency.is_some_and(|x| x > 0.0 && x < 1.0), "{e:?}");
    assert!(o.notes().is_empty(), "{:?}", o.notes());
}

/// The simulation II flag appears exactly when the peak ratio exceeds 1
/// (slow fibres at activation 0.2 cross 1 between scales 17 and 18).
#[test]
fn the_simulation_ii_flag_appears_exactly_above_the_unloaded_maximum() {
    let mut seen = (false, false);
    for scale in [10, 17, 18, 25] {
        let o = run(&format!(
            "protocol = \"prestretch\"\nfibre = \"slow\"\nactivation = 0.2\nscale = {scale}\n"
        ));
        let ratio = o.shortening().unwrap().max_strain_rate_ratio;
        let flagged = o.notes().iter().any(|n| n.contains("unloaded maximum"));
        println!("scale {scale}: ratio {ratio}, flagged {flagged}");
        assert_eq!(flagged, ratio > 1.0, "scale {scale}: ratio {ratio}");
        seen.0 |= flagged;
        seen.1 |= !flagged;
    }
    assert_eq!(seen, (true, true), "both cases occur");
    // Simulation I is never flagged.
    let o = run("fibre = \"slow\"\nactivation = 0.2\nscale = 25\n");
    assert!(!o.notes().iter().any(|n| n.contains("unloaded maximum")));
}

/// An ordinary run's energy balance closes within its bound; a residual
/// beyond it is noted.
#[test]
fn the_energy_residual_is_judged_against_a_tolerance_bound() {
    use massmuscle::protocol::notes::energy_residual_bound;
    let mut o = run(&heavy_loop());
    let bound = energy_residual_bound(&o).unwrap();
    let residual = o.energy.unwrap().residual;
    assert!(
        residual.abs() < 0.1 * bound,
        "{residual:e} against {bound:e}"
    );
    assert!(!o.notes().iter().any(|n| n.contains("energy balance")));
    // The same outcome with its residual past the bound.
    let mut e = o.energy.unwrap();
    e.residual = 2.0 * bound;
    o.energy = Some(e);
    assert!(
        o.notes().iter().any(|n| n.contains("energy balance off")),
        "{:?}",
        o.notes()
    );
}

/// Issue 23 item 21, the impulsive case: a strain table stepping by 0.3 in
/// 1 ns at scale 660 drives energy terms of 2e12 J. Judged by the
/// tolerance-based bound, its balance holds (residual about 1e-6 of the
/// largest term at atol 1e-6), and with the tolerances that ran it the
/// bound is not so loose that a residual of 1e-3 of the largest term would
/// pass unnoted.
#[test]
fn an_impulsive_strain_table_is_judged_by_the_tolerance_bound() {
    use massmuscle::protocol::notes::energy_residual_bound;
    let dir = std::env::temp_dir().join(format!("massmuscle-impulse-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let table = dir.join("impulse.csv");
    std::fs::write(
        &table,
        "time_s,strain\n0,0\n0.01,0\n0.010000001,0.3\n0.03,0.3\n",
    )
    .unwrap();
    let mut o = run(&format!(
        "protocol = \"strain-table\"\nstrain-file = \"{}\"\nscale = 660\natol = 1e-6\nmasses = 8\n",
        table.display()
    ));
    let e = o.energy.unwrap();
    let largest = [e.kinetic, e.work_active, e.work_passive, e.work_load]
        .iter()
        .fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(largest > 1e12, "the energies are large: {largest:e}");
    assert!(
        e.residual.abs() < 1e-5 * largest,
        "{:e} of {largest:e}",
        e.residual
    );
    let bound = energy_residual_bound(&o).unwrap();
    assert!(e.residual.abs() <= bound);
    assert!(bound < 1e-3 * largest, "bound {bound:e} of {largest:e}");
    assert!(!o.notes().iter().any(|n| n.contains("energy balance")));
    let mut off = e;
    off.residual = 1e-3 * largest;
    o.energy = Some(off);
    assert!(
        o.notes().iter().any(|n| n.contains("energy balance off")),
        "{:?}",
        o.notes()
    );
    std::fs::remove_dir_all(&dir).ok();
}
