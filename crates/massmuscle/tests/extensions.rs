//! The extensions of docs/model.md sections 8-10 (every parameter, damping,
//! excitation and activation dynamics, heterogeneous muscles) and the
//! guarantee that, with all of them at their defaults, the study's results
//! are what they were (a stored checksum of its table).

use massmuscle::config::SimulationConfig;
use massmuscle::protocol::{simulate, Outcome};
mod common;
use toml::{Table, Value};

/// The free-contraction metrics of a simulation I or II.
fn peak(o: &massmuscle::Outcome) -> &massmuscle::protocol::ShorteningMetrics {
    o.shortening().expect("a free contraction")
}

fn config(toml_text: &str) -> SimulationConfig {
    SimulationConfig::from_toml_str(toml_text).unwrap()
}

fn run(toml_text: &str) -> Outcome {
    simulate(&config(toml_text).resolve().unwrap(), false).unwrap()
}

fn run_recorded(toml_text: &str) -> Outcome {
    simulate(&config(toml_text).resolve().unwrap(), true).unwrap()
}

/// FNV-1a, 64 bits: enough to notice any change of a file.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf29ce484222325, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x100000001b3)
    })
}

/// A fingerprint of the platform's `powf` and `exp` on arguments of the
/// range the study's segments see. The force-length curves no longer call
/// them (`model::fastmath`, issue 26), but the solver's step-size control
/// does (`powf` in `solve/radau5.rs`): a libm that rounds one of them
/// differently can still move the table at the level of the integration
/// error, not of the model.
fn libm_fingerprint() -> u64 {
    let mut bytes = Vec::new();
    for k in 0..4096 {
        let stretch = 0.6 + 0.8 * k as f64 / 4096.0;
        for x in [
            stretch.powf(1.55),
            stretch.powf(0.25),
            stretch.powf(2.12 - 1.0),
            (-stretch).exp(),
            (-4.606 + 5.0 * stretch).exp(),
        ] {
            bytes.extend(x.to_bits().to_le_bytes());
        }
    }
    fnv1a(&bytes)
}

/// [`libm_fingerprint`] of the libm the checksums below were recorded
/// with (glibc 2.36, x86-64).
const RECORDED_LIBM: u64 = 0xb284_544f_7111_3eff;

/// A tripwire for refactors meant to change nothing: the study table
/// (every line but the first, which names the version) byte for byte.
/// Accuracy is judged by `tests/converged.rs` against the converged table;
/// a solver change that moves results updates this checksum in the same
/// commit, saying which columns moved and by how much.
/// Last moved by the order-reduction factor at power 3 (`solve::radau5`,
/// issue 26): against the table before, peak rates and ratios moved by at
/// most 1.06e-6 relative (simulation II; simulation I 2.5e-8), `t_peak`
/// 1.6e-5, `length_at_peak` 2.2e-6, prestretch 3.3e-7 absolute, the same
/// statuses; the worst error per column against the converged table went
/// from 3.4e-8 to 2.8e-8 (simulation I's rates), 4.7e-7 to 1.05e-6
/// (simulation II's), 9.9e-6 to 6.4e-6 (`t_peak`), all within budget.
/// Lines 2.. have sha256
/// 0ec65571ef8eda778a4bec50526f33db6a3d8bf3f05973bf6d37fb4a7873efb7.
/// Before that, moved by simulation II's scan on sign runs
/// (`protocol::prestretch`, issue 26): Brent's method starts from a sign run's residual at a
/// bracket end, so simulation II's rows moved within the root's tolerance
/// (prestretch by at most 4.8e-11 absolute, peak rates and ratios 5.3e-11,
/// `length_at_peak` 8.8e-11, `t_peak` 2.0e-10 relative), simulation I's
/// not at all, the same statuses and messages; the worst error per column
/// against the converged table is unchanged to three digits.
/// Lines 2.. have sha256
/// 2c6ecffd965afbec3fed0cb89e40b042ee0cfcf68482f088d2fc2fd785eddb6c.
/// Before that, moved by the first step's tenfold cut after a Newton
/// failure and the refined kink slopes after one (`solve::radau5`,
/// `Chain::refine_kink_slopes`, issue 26): against the table before, peak
/// rates and ratios moved by at most 7.6e-7 relative (simulation II;
/// simulation I 5.4e-8), `t_peak` 1.2e-5, `length_at_peak` 2.7e-6,
/// prestretch 3.5e-7 absolute, the same statuses and messages; the worst
/// error per column against the converged table went: ratio I 2.29e-8 ->
/// 3.40e-8, ratio II 5.66e-7 -> 4.66e-7, `t_peak` I 8.0e-6 -> 9.4e-6, II
/// 4.6e-6 -> 9.9e-6, `length_at_peak` I 2.1e-6 -> 1.4e-6, II 3.1e-7 ->
/// 2.5e-7, prestretch 2.0e-7 -> 1.7e-7, all within budget.
/// (lines 2.. sha256
/// 16649bf0e7012cf665a68b5375a4220b225ecff76a7ea75fdf7439e9ac4a24ec; before:
/// d0acb554d598af65203686fa17f1ed7e48c35566ebe0aab566f2c8909c28479c from the
/// curves' own `exp`, `ln` and `x^w`, `model::fastmath`, which moved every
/// column by at most 9.6e-12 relative;
/// e6172caf409bb351f9e246beb56abb8c742c11e4247dca5e9cf18ba3034df2d4 from
/// the simulation II note, issue 25 item 4, which moved nothing but the
/// `message` of the 119 rows whose peak ratio exceeds 1;
/// f368e6e0ca68b374b390cd7ce76ec9376e1af3f860ba0632bfb5429e27f70192, and
/// 2c268f60811c6490c6291e8bee0b94cb8694f8bcfff0244ec7d8c865dbed762a from
/// commit c07688d to 11ea2b7).
#[test]
#[ignore = "heavy: scripts/test runs it (cargo test -- --include-ignored)"]
fn the_study_table_is_bit_for_bit_what_it_was() {
    let text = common::seed_study_table();
    let (first, rest) = text.split_once('\n').unwrap();
    assert!(first.starts_with("# massmuscle "), "{first}");
    assert_eq!(rest.lines().count(), 901);
    // Issue 23, item 1: unique column names.
    let header: Vec<&str> = rest.lines().next().unwrap().split(',').collect();
    let unique: std::collections::BTreeSet<&str> = header.iter().copied().collect();
    assert_eq!(unique.len(), header.len(), "{header:?}");
    // Issue 23 renamed the metric column `prestretch` to `prestretch_used`
    // (an input key's name): with the old name back, every byte is what
    // it was; as written now the header differs and nothing else.
    // The bytes are held where the curves' functions are the recorded
    // ones; on another libm the converged-table test (tests/converged.rs)
    // still holds every column to its budget.
    let libm = libm_fingerprint();
    if libm != RECORDED_LIBM {
        eprintln!(
            "this platform's powf/exp differ from the recorded libm's (fingerprint {libm:#018x}, recorded {RECORDED_LIBM:#018x}): the bit checksum is not enforced here; tests/converged.rs holds the accuracy"
        );
        return;
    }
    let (header, rows) = rest.split_once('\n').unwrap();
    let old_header = header.replace("prestretch_used", "prestretch");
    assert_eq!(
        fnv1a(format!("{old_header}\n{rows}").as_bytes()),
        0xa8c7_669e_0fb1_3c78,
        "study.csv changed: a deliberate solver change must say so and update this checksum"
    );
    assert_eq!(fnv1a(rest.as_bytes()), 0x933a_45a8_4523_675a);
    // Without the simulation II notes, the numbers and every other byte
    // are those of the solver of issue 26 (the first-step cut, the refined
    // kink slopes, the order-reduction factor's power 3) with the scan on
    // sign runs.
    let note = |line: &str| -> String {
        let Some(k) = line.find("peak strain rate above the unloaded maximum") else {
            return line.to_string();
        };
        let end = k + line[k..].find("inertia effect").unwrap() + "inertia effect".len();
        match (&line[..k], &line[end..]) {
            // The note alone, quoted; or after the status's own message.
            (head, "\"") if head.ends_with(",\"") => head[..head.len() - 1].to_string(),
            (head, tail) => format!("{}{tail}", head.strip_suffix("; ").unwrap()),
        }
    };
    let stripped: Vec<String> = rows.lines().map(note).collect();
    assert_eq!(rows.matches("unloaded maximum").count(), 119);
    assert_eq!(
        fnv1a(format!("{old_header}\n{}\n", stripped.join("\n")).as_bytes()),
        0xbd9f_5053_821a_5590
    );
}

#[test]
fn activation_follows_the_closed_form_under_a_constant_excitation() {
    let o = run_recorded(
        "excitation = \"step\"\nexcitation-max = 0.7\ninitial-activation = 0.2\nt-end = 0.05\nrtol = 1e-11\natol = 1e-13\nscale = 2\n",
    );
    let traj = o.trajectory.unwrap();
    let d = o.plan.muscle.drive.as_ref().unwrap();
    let mut worst: f64 = 0.0;
    for k in 0..traj.len() {
        let a = traj.state(k)[traj.dim - 1];
        worst = worst.max((a - d.closed_form(0.7, 0.2, traj.t[k])).abs());
        assert_eq!(traj.input[k], 0.7);
    }
    assert!(worst < 1e-10, "activation error {worst:e}");
}

#[test]
fn the_step_onset_and_offset_are_breakpoints_no_step_crosses() {
    let o = run_recorded(
        "excitation = \"step\"\nexcitation-on = 0.0037\nexcitation-off = 0.0151\nt-end = 0.03\nfibre = \"slow\"\nscale = 3\n",
    );
    let traj = o.trajectory.unwrap();
    for edge in [0.0037, 0.0151] {
        assert!(traj.t.contains(&edge), "no step ends at {edge}");
        assert!(
            traj.t.windows(2).all(|w| !(w[0] < edge && edge < w[1])),
            "a step crosses {edge}"
        );
    }
    // Off before the onset, on between, off after (the samples at an
    // edge show the value after it).
    for (t, u) in traj.t.iter().zip(&traj.input) {
        let expected = if (0.0037..0.0151).contains(t) {
            1.0
        } else {
            0.0
        };
        assert_eq!(*u, expected, "u({t})");
    }
    // Before the onset the activation stays 0; after the offset it decays.
    let a = |k: usize| traj.state(k)[traj.dim - 1];
    let k_on = traj.t.iter().position(|&t| t == 0.0037).unwrap();
    assert!((0..=k_on).all(|k| a(k) == 0.0));
    let k_off = traj.t.iter().position(|&t| t == 0.0151).unwrap();
    assert!((k_off + 1..traj.len()).all(|k| a(k) < a(k - 1)));
}

#[test]
fn bursts_edges_are_honoured() {
    let o = run_recorded(
        "excitation = \"bursts\"\nburst-frequency = 50\nduty = 0.3\nexcitation-on = 0.002\nt-end = 0.05\nscale = 2\n",
    );
    let traj = o.trajectory.unwrap();
    for k in 0..3 {
        for edge in [0.002 + k as f64 / 50.0, 0.002 + (k as f64 + 0.3) / 50.0] {
            assert!(
                traj.t.iter().any(|&t| (t - edge).abs() < 1e-15),
                "no step ends at {edge}"
            );
        }
    }
}

#[test]
fn a_fast_step_of_excitation_tends_to_the_constant_activation_result() {
    // With T_act -> 0 the activation jumps to its steady state
    // u / (beta + (1 - beta) u) (not u: see docs/model.md 9).
    let u = 0.5;
    let a_ss = u / (0.8 + 0.2 * u);
    let constant = run(&format!("scale = 10\nactivation = {a_ss}\n"));
    let mut errors = vec![];
    for t_act in [1e-3, 1e-4, 1e-5] {
        let o = run(&format!(
            "scale = 10\nexcitation = \"step\"\nexcitation-max = {u}\nactivation-time = {t_act}\n"
        ));
        errors.push((peak(&o).max_strain_rate / peak(&constant).max_strain_rate - 1.0).abs());
    }
    assert!(errors[0] > errors[1] && errors[1] > errors[2], "{errors:?}");
    assert!(errors[2] < 1e-4, "{errors:?}");
}

#[test]
fn uniform_profiles_equal_the_homogeneous_muscle_bit_for_bit() {
    let base = "scale = 4\nactivation = 0.6\nmasses = 9\n";
    let homogeneous = run(base);
    for extra in [
        "activation-weights = [1, 1, 1, 1, 1, 1, 1, 1]\n",
        "area-profile = 1.0\n",
        "mass-profile = { from = 1, to = 1 }\n",
        "activation-weights = 1\narea-profile = [1, 1, 1, 1, 1, 1, 1, 1]\nmass-profile = [1, 1, 1, 1, 1, 1, 1, 1, 1]\n",
    ] {
        let o = run(&format!("{base}{extra}"));
        assert_eq!(peak(&o).max_strain_rate, peak(&homogeneous).max_strain_rate, "{extra}");
        assert_eq!(peak(&o).t_peak, peak(&homogeneous).t_peak, "{extra}");
        assert_eq!(o.y_final, homogeneous.y_final, "{extra}");
    }
    for (fraction, fibre) in [(1.0, "fast"), (0.0, "slow")] {
        let mix = run(&format!(
            "scale = 4\nactivation = 0.6\nfast-fraction = {fraction}\n"
        ));
        let preset = run(&format!(
            "scale = 4\nactivation = 0.6\nfibre = \"{fibre}\"\n"
        ));
        assert_eq!(
            peak(&mix).max_strain_rate,
            peak(&preset).max_strain_rate,
            "{fibre}"
        );
        assert_eq!(mix.y_final, preset.y_final, "{fibre}");
        assert_eq!(
            peak(&mix).max_strain_rate_ratio,
            peak(&preset).max_strain_rate_ratio
        );
    }
    let (w, q) = (0.5, 0.6);
    let weighted = run(&format!(
        "scale = 4\nactivation = {q}\nactivation-weights = {w}\n"
    ));
    let scaled = run(&format!("scale = 4\nactivation = {}\n", w * q));
    assert_eq!(
        peak(&weighted).max_strain_rate,
        peak(&scaled).max_strain_rate
    );
    assert_eq!(weighted.y_final, scaled.y_final);
}

#[test]
fn heterogeneity_changes_the_result_in_the_expected_direction() {
    let base = run("scale = 10\nactivation = 0.6\n");
    // Weaker distal segments and extra mass both slow the muscle.
    let weak = run("scale = 10\nactivation = 0.6\nactivation-weights = { from = 1.0, to = 0.5 }\n");
    let heavy = run("scale = 10\nactivation = 0.6\nadded-mass = 0.85\n");
    assert!(peak(&weak).max_strain_rate > peak(&base).max_strain_rate);
    assert!(peak(&heavy).max_strain_rate > peak(&base).max_strain_rate);
    // Extra mass spread evenly is the same as a denser muscle.
    let dense = run("scale = 10\nactivation = 0.6\ndensity = 1961\n");
    assert!((peak(&heavy).max_strain_rate / peak(&dense).max_strain_rate - 1.0).abs() < 1e-7);
    // Damping always slows the muscle.
    let damped = run("scale = 10\nactivation = 0.6\ndamping = 0.1\n");
    assert!(peak(&damped).max_strain_rate > peak(&base).max_strain_rate);
}

#[test]
fn geometric_similarity_holds_for_a_custom_base_muscle() {
    // Pi = |epsdot0| L0 sqrt(rho / sigma0) is the only group that matters:
    // halving L0 and doubling |epsdot0| (and the curve constants equal)
    // gives the same normalised result, at peak times twice as short.
    let custom = "optimal-length = 0.05\narea = 4e-5\ndensity = 1000\nmax-stress = 300e3\ncurvature = 0.25\nskewness = 0.7\nroundness = 2.0\nwidth = 0.35\npassive-c1 = -12.0\npassive-c2 = 8.0\nactivation = 0.5\nscale = 6\n";
    let a = run(&format!("{custom}epsdot0 = -4\n"));
    let b = run(&format!(
        "{}epsdot0 = -8\n",
        custom.replace("optimal-length = 0.05", "optimal-length = 0.025")
    ));
    let (pa, pb) = (
        a.plan.muscle.inertia_number(),
        b.plan.muscle.inertia_number(),
    );
    assert!((pa / pb - 1.0).abs() < 1e-14);
    assert!((peak(&a).max_strain_rate_ratio / peak(&b).max_strain_rate_ratio - 1.0).abs() < 1e-7);
    assert!((peak(&a).length_at_peak - peak(&b).length_at_peak).abs() < 1e-6);
    assert!((peak(&a).t_peak / (2.0 * peak(&b).t_peak) - 1.0).abs() < 1e-5);
}

#[test]
fn energy_balances_with_damping_and_activation_dynamics() {
    let cfg = config(
        "scale = 5\nexcitation = \"step\"\nexcitation-off = 0.03\ndamping = 0.2\nt-end = 0.06\nrtol = 1e-9\nactivation-weights = { from = 1, to = 0.6 }\nmass-profile = { from = 2, to = 1 }\n",
    );
    let o = simulate(&cfg.resolve().unwrap(), false).unwrap();
    let e = o.energy.unwrap();
    let scale =
        e.work_active.abs() + e.work_passive.abs() + e.work_damping.abs() + e.work_load.abs();
    assert!(
        e.work_damping < 0.0,
        "dampers only absorb: {}",
        e.work_damping
    );
    assert!(
        e.residual.abs() < 1e-7 * scale,
        "residual {} of {scale}",
        e.residual
    );
    assert!(
        (e.work_passive - e.passive_energy_released).abs() < 1e-7 * scale,
        "passive work {} vs released {}",
        e.work_passive,
        e.passive_energy_released
    );
}

#[test]
fn profiles_in_a_sweep_spec_are_values_not_sweeps() {
    let spec = massmuscle::study::SweepSpec::parse(
        "masses = 4\nactivation-weights = { from = 1, to = 0.5 }\narea-profile = [[1, 1, 1], [1, 2, 3]]\n",
    )
    .unwrap();
    assert_eq!(spec.points.len(), 2);
    let w = spec.points[0]
        .plan
        .muscle
        .profiles
        .activation_weights
        .clone()
        .unwrap();
    assert_eq!(w, vec![1.0, 0.75, 0.5]);
    assert_eq!(
        spec.points[1].plan.muscle.profiles.area,
        Some(vec![1.0, 2.0, 3.0])
    );
}

#[test]
fn the_resolved_config_reproduces_a_heterogeneous_run_bit_for_bit() {
    let plan = config(
        "scale = 3\nexcitation = \"bursts\"\nburst-frequency = 30\nduty = 0.4\nt-end = 0.05\nfast-fraction = { from = 0, to = 1 }\narea-profile = { from = 1.2, to = 0.8 }\ndamping = 0.05\n",
    )
    .resolve()
    .unwrap();
    let text = toml::to_string(&plan.to_config()).unwrap();
    let again = SimulationConfig::from_toml_str(&text)
        .unwrap()
        .resolve()
        .unwrap();
    assert_eq!(plan, again);
    let (a, b) = (
        simulate(&plan, false).unwrap(),
        simulate(&again, false).unwrap(),
    );
    assert_eq!(a.y_final, b.y_final);
}

#[test]
fn every_new_key_rejects_bad_values_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let file = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    let unsorted = file("u.csv", "time_s,excitation\n0,0\n0.2,1\n0.1,0.5\n");
    let out_of_range = file("r.csv", "time_s,excitation\n0,0\n0.1,1.5\n");
    let malformed = file("m.csv", "time_s,excitation\n0,0\n0.1\n");
    let empty = file("e.csv", "time_s,excitation\n");
    let cases: Vec<(String, &str)> = vec![
        (
            "masses = 5\nactivation-weights = [1, 1, 1]".into(),
            "activation-weights",
        ),
        ("activation-weights = 1.2".into(), "activation-weights"),
        (
            "activation-weights = { from = 1, to = -0.1 }".into(),
            "activation-weights",
        ),
        (
            "masses = 4\nfast-fraction = [0, 0.5, 2]".into(),
            "fast-fraction",
        ),
        (
            "fast-fraction = 0.5\nfibre = \"slow\"".into(),
            "fast-fraction",
        ),
        ("area-profile = 0".into(), "area-profile"),
        (
            "masses = 4\nmass-profile = [1, 1, 1]".into(),
            "mass-profile",
        ),
        ("mass-profile = -1".into(), "mass-profile"),
        ("added-mass = -0.5".into(), "added-mass"),
        ("damping = -0.1".into(), "damping"),
        ("skewness = 0".into(), "skewness"),
        ("roundness = 1".into(), "roundness"),
        ("width = -1".into(), "width"),
        ("passive-c2 = 0".into(), "passive-c2"),
        ("eccentric-plateau = 1.8".into(), "eccentric-plateau"),
        ("eccentric-slope = 0".into(), "eccentric-slope"),
        ("optimal-length = 0".into(), "optimal-length"),
        ("max-stress = -1".into(), "max-stress"),
        ("excitation = \"sine\"".into(), "excitation"),
        (
            "excitation = \"step\"\nexcitation-max = 1.5".into(),
            "excitation-max",
        ),
        (
            "excitation = \"step\"\nexcitation-on = -1".into(),
            "excitation-on",
        ),
        (
            "excitation = \"step\"\nexcitation-on = 0.2\nexcitation-off = 0.1".into(),
            "excitation-off",
        ),
        ("excitation = \"bursts\"".into(), "burst-frequency"),
        (
            "excitation = \"bursts\"\nburst-frequency = 2\nduty = 1".into(),
            "duty",
        ),
        (
            "excitation = \"step\"\nactivation-time = 0".into(),
            "activation-time",
        ),
        (
            "excitation = \"step\"\nactivation-beta = 0".into(),
            "activation-beta",
        ),
        (
            "excitation = \"step\"\ninitial-activation = 2".into(),
            "initial-activation",
        ),
        ("excitation-on = 0.1".into(), "excitation-on"),
        ("excitation = \"step\"\nduty = 0.5".into(), "duty"),
        ("activation-time = 0.01".into(), "activation-time"),
        ("excitation = \"table\"".into(), "excitation-file"),
        (
            "excitation = \"table\"\nexcitation-file = \"/nonexistent.csv\"".into(),
            "excitation-file",
        ),
        (
            format!("excitation = \"table\"\nexcitation-file = {unsorted:?}"),
            "excitation-file",
        ),
        (
            format!("excitation = \"table\"\nexcitation-file = {out_of_range:?}"),
            "excitation-file",
        ),
        (
            format!("excitation = \"table\"\nexcitation-file = {malformed:?}"),
            "excitation-file",
        ),
        (
            format!("excitation = \"table\"\nexcitation-file = {empty:?}"),
            "excitation-file",
        ),
        (
            format!(
                "excitation = \"table\"\nexcitation-file = {:?}",
                dir.path().display()
            ),
            "excitation-file",
        ),
    ];
    for (text, key) in cases {
        let err = match SimulationConfig::from_toml_str(&text) {
            Err(e) => e,
            Ok(c) => c.resolve().expect_err(&text),
        };
        assert_eq!(err.field, key, "{text}: {err}");
        assert!(err.to_string().contains("allowed"), "{err}");
    }
}

#[test]
fn a_table_excitation_is_linear_between_rows_and_held_outside() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("u.csv");
    std::fs::write(
        &csv,
        "# a ramp\ntime_s,excitation\n0.002,0\n0.012,1\n0.03,0.4\n",
    )
    .unwrap();
    let mut table = Table::new();
    table.insert("excitation".into(), Value::String("table".into()));
    table.insert(
        "excitation-file".into(),
        Value::String(csv.display().to_string()),
    );
    table.insert("t-end".into(), Value::Float(0.04));
    let plan = SimulationConfig::from_table(table)
        .unwrap()
        .resolve()
        .unwrap();
    let traj = simulate(&plan, true).unwrap().trajectory.unwrap();
    for (t, u) in traj.t.iter().zip(&traj.input) {
        let expected = if *t <= 0.002 {
            0.0
        } else if *t <= 0.012 {
            (t - 0.002) / 0.01
        } else if *t <= 0.03 {
            1.0 - 0.6 * (t - 0.012) / 0.018
        } else {
            0.4
        };
        assert!(
            (u - expected).abs() < 1e-12,
            "u({t}) = {u}, expected {expected}"
        );
    }
    for row in [0.002, 0.012, 0.03] {
        assert!(traj.t.contains(&row), "rows are breakpoints: {row}");
    }
}
