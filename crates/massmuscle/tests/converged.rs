//! The accuracy rule of issue 26: the seed study at the default tolerances
//! against the converged table (`reference/converged/study.csv`, the same
//! study at rtol 1e-12, atol 1e-14; provenance in
//! `reference/converged/README.md`). Every column has a budget; the test
//! prints the worst error of each column and the row it is in.
//!
//! Budgets (relative unless said): statuses identical; simulation I's peak
//! strain rate and ratio 1e-6; `t_peak` and `length_at_peak` 1e-4 (an
//! extremum's location is only square-root conditioned); prestretch 1e-4
//! absolute; simulation II's peak rate and ratio 1e-4 (they inherit the
//! prestretch's error).

mod common;

/// The converged table, stored in the repository.
const CONVERGED: &str = include_str!("../../../reference/converged/study.csv");

/// One row of a study table: its name (the coordinates), the status and
/// the numeric cells by column name (`None` for an empty cell).
#[derive(Clone, Debug)]
struct Row {
    name: String,
    simulation: String,
    status: String,
    values: Vec<(String, Option<f64>)>,
}

/// Splits one CSV line; a quoted field may hold commas and doubled quotes
/// (the study's `message` column).
fn fields(line: &str) -> Vec<String> {
    let mut out = vec![];
    let mut cur = String::new();
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(std::mem::take(&mut cur)),
            _ => cur.push(c),
        }
    }
    out.push(cur);
    out
}

/// The numeric columns, each with its budget and whether it is absolute.
const NUMERIC: [&str; 6] = [
    "mass_kg",
    "prestretch_used",
    "max_strain_rate",
    "max_strain_rate_ratio",
    "t_peak",
    "length_at_peak",
];

fn parse(text: &str) -> Vec<Row> {
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header = fields(lines.next().expect("a header"));
    let col = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
    };
    let (fibre, activation, scale) = (col("fibre"), col("activation"), col("scale"));
    let (simulation, status) = (col("simulation"), col("status"));
    lines
        .map(|line| {
            let f = fields(line);
            assert_eq!(f.len(), header.len(), "{line}");
            Row {
                name: format!(
                    "{} q={} scale={} sim {}",
                    f[fibre], f[activation], f[scale], f[simulation]
                ),
                simulation: f[simulation].clone(),
                status: f[status].clone(),
                values: NUMERIC
                    .iter()
                    .map(|c| {
                        let cell = &f[col(c)];
                        let v = (!cell.is_empty()).then(|| {
                            cell.parse::<f64>()
                                .unwrap_or_else(|e| panic!("{c} {cell}: {e}"))
                        });
                        (c.to_string(), v)
                    })
                    .collect(),
            }
        })
        .collect()
}

/// The budget of column `c` in a row of simulation `sim`: (bound, absolute?).
fn budget(c: &str, sim: &str) -> (f64, bool) {
    match (c, sim) {
        ("mass_kg", _) => (1e-14, false),
        ("prestretch_used", _) => (1e-4, true),
        ("max_strain_rate" | "max_strain_rate_ratio", "I") => (1e-6, false),
        ("max_strain_rate" | "max_strain_rate_ratio", _) => (1e-4, false),
        ("t_peak" | "length_at_peak", _) => (1e-4, false),
        _ => unreachable!("{c}"),
    }
}

/// The worst error of one column (over the rows of one simulation).
#[derive(Debug, Default, Clone)]
struct Worst {
    error: f64,
    row: String,
}

/// Compares `got` with the converged rows: every violation, and the worst
/// error per (column, simulation) in a stable order.
fn compare(got: &[Row], converged: &[Row]) -> (Vec<String>, Vec<(String, Worst, f64)>) {
    let mut violations = vec![];
    let mut worst = std::collections::BTreeMap::<(String, String), Worst>::new();
    if got.len() != converged.len() {
        violations.push(format!("{} rows, converged {}", got.len(), converged.len()));
        return (violations, vec![]);
    }
    for (g, c) in got.iter().zip(converged) {
        if g.name != c.name {
            violations.push(format!(
                "row {} where the converged table has {}",
                g.name, c.name
            ));
            continue;
        }
        if g.status != c.status {
            violations.push(format!(
                "{}: status {} (converged {})",
                g.name, g.status, c.status
            ));
        }
        for ((col, gv), (_, cv)) in g.values.iter().zip(&c.values) {
            let (bound, absolute) = budget(col, &c.simulation);
            let error = match (gv, cv) {
                (None, None) => continue,
                (Some(a), Some(b)) if absolute => (a - b).abs(),
                (Some(a), Some(b)) => (a - b).abs() / b.abs().max(f64::MIN_POSITIVE),
                _ => f64::INFINITY,
            };
            // A NaN error is a violation too.
            if error.is_nan() || error > bound {
                violations.push(format!(
                    "{}: {col} {gv:?} against {cv:?}: error {error:.3e} > {bound:e}",
                    g.name
                ));
            }
            let w = worst
                .entry((col.clone(), c.simulation.clone()))
                .or_default();
            if error > w.error || w.row.is_empty() {
                *w = Worst {
                    error,
                    row: g.name.clone(),
                };
            }
        }
    }
    let worst = worst
        .into_iter()
        .map(|((col, sim), w)| (format!("{col} (sim {sim})"), w, budget(&col, &sim).0))
        .collect();
    (violations, worst)
}

/// The N-convergence table the seed report shows (stored in
/// `reference/convergence/`, measured by `massmuscle study --name
/// convergence`) is of these N = 16 results: each stored `at_16` equals the
/// study's ratio to 1e-9 relative, so a model change that moves them
/// fails here until the table is measured again.
fn stored_convergence_is_of_these_results(got: &[Row]) {
    let stored: serde_json::Value = serde_json::from_str(include_str!(
        "../../../reference/convergence/convergence.json"
    ))
    .unwrap();
    let rows = stored["rows"].as_array().unwrap();
    assert_eq!(rows.len(), got.len());
    let text = |r: &serde_json::Value, k: &str| r[k].as_str().unwrap().to_string();
    let mut worst: f64 = 0.0;
    for r in rows {
        let name = format!(
            "{} q={} scale={} sim {}",
            text(r, "fibre"),
            text(r, "activation"),
            text(r, "scale"),
            text(r, "simulation")
        );
        let row = got
            .iter()
            .find(|g| g.name == name)
            .unwrap_or_else(|| panic!("{name} is not in the study"));
        let ratio = row
            .values
            .iter()
            .find(|(c, _)| c == "max_strain_rate_ratio")
            .and_then(|(_, v)| *v)
            .unwrap();
        let at_16 = r["at_16"].as_f64().unwrap();
        worst = worst.max(((ratio - at_16) / at_16).abs());
    }
    println!("stored N-convergence table against these N = 16 ratios: worst {worst:.2e}");
    assert!(
        worst < 1e-9,
        "the stored N-convergence table is of other results: {worst:e}"
    );
}

/// The study at the default tolerances holds every column to its budget.
#[test]
#[ignore = "heavy: scripts/test runs it (cargo test -- --include-ignored)"]
fn the_study_at_default_tolerances_is_within_budget_of_the_converged_table() {
    let converged = parse(CONVERGED);
    assert_eq!(converged.len(), 900);
    let text = common::seed_study_table();
    let got = parse(&text);
    stored_convergence_is_of_these_results(&got);
    let (violations, worst) = compare(&got, &converged);
    println!("worst error per column against reference/converged/study.csv:");
    for (column, w, bound) in &worst {
        println!(
            "  {column:34} {:.2e} (budget {bound:e})  at {}",
            w.error, w.row
        );
    }
    assert!(
        violations.is_empty(),
        "{} violations:\n{}",
        violations.len(),
        violations.join("\n")
    );
}

/// The comparison itself can fail: one cell moved just past its budget, a
/// changed status, or a lost value is caught; a move inside the budget is not.
#[test]
fn the_comparison_catches_a_cell_past_its_budget() {
    let converged = parse(CONVERGED);
    let (none, worst) = compare(&converged, &converged);
    assert!(none.is_empty(), "{none:?}");
    assert!(worst.iter().all(|(_, w, _)| w.error == 0.0));
    let first_ok = |sim: &str| {
        converged
            .iter()
            .position(|r| r.simulation == sim && r.status == "ok")
            .unwrap()
    };
    let moved = |row: usize, col: &str, f: &dyn Fn(f64) -> f64| {
        let mut rows = converged.clone();
        let cell = rows[row].values.iter_mut().find(|(c, _)| c == col).unwrap();
        cell.1 = cell.1.map(f);
        compare(&rows, &converged).0
    };
    let i = first_ok("I");
    let ii = first_ok("II");
    assert_eq!(moved(i, "max_strain_rate", &|x| x * (1.0 + 2e-6)).len(), 1);
    assert!(moved(i, "max_strain_rate", &|x| x * (1.0 + 5e-7)).is_empty());
    assert_eq!(moved(ii, "max_strain_rate", &|x| x * (1.0 + 2e-4)).len(), 1);
    assert!(moved(ii, "max_strain_rate", &|x| x * (1.0 + 5e-5)).is_empty());
    assert_eq!(moved(ii, "prestretch_used", &|x| x + 2e-4).len(), 1);
    assert_eq!(moved(i, "t_peak", &|x| x * (1.0 - 2e-4)).len(), 1);
    assert_eq!(moved(i, "length_at_peak", &|_| f64::NAN).len(), 1);
    let mut rows = converged.clone();
    rows[i].status = "peak_not_interior".into();
    rows[ii].values[1].1 = None;
    assert_eq!(compare(&rows, &converged).0.len(), 2);
}

/// The converged table is what it says: simulation II's found prestretch
/// puts the peak at L0 (to far below the default run's error), and
/// simulation I starts from L0 (no prestretch).
#[test]
fn the_converged_table_puts_simulation_ii_peaks_at_l0() {
    let converged = parse(CONVERGED);
    let value = |r: &Row, c: &str| r.values.iter().find(|(n, _)| n == c).unwrap().1;
    let mut worst: f64 = 0.0;
    for r in &converged {
        match (r.simulation.as_str(), r.status.as_str()) {
            ("II", "ok") => {
                let l = value(r, "length_at_peak").unwrap();
                worst = worst.max((l - 1.0).abs());
                let p = value(r, "prestretch_used").unwrap();
                assert!(p > 0.0 && p <= 0.5, "{}: prestretch {p}", r.name);
            }
            ("I", _) => assert_eq!(value(r, "prestretch_used"), None, "{}", r.name),
            _ => {}
        }
    }
    println!("simulation II, ok rows: max |L/L0 - 1| at the peak {worst:.1e}");
    assert!(worst < 1e-9, "{worst:e}");
}
