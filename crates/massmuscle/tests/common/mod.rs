//! Helpers shared by the core crate's test binaries.

use massmuscle::study::{run_study, SweepOptions};

/// `study.csv` of the seed study at the default tolerances (N = 16, two
/// worker threads), as `massmuscle study` writes it.
pub fn seed_study_table() -> String {
    let dir = tempfile::tempdir().unwrap();
    let opts = SweepOptions {
        jobs: Some(2),
        ..Default::default()
    };
    run_study(dir.path(), 16, &opts, &|_, _| {}).unwrap();
    std::fs::read_to_string(dir.path().join("study.csv")).unwrap()
}
