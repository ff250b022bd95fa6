//! The library without its default features is lean (issue 20): a Rust
//! user who only wants `simulate()` compiles no figure, image, font,
//! thread-pool or file-lock crate. Asked of cargo itself, so a dependency
//! added without a feature gate fails here.

use std::process::Command;

fn tree(features: &[&str]) -> String {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "tree",
            "--offline",
            "-p",
            "massmuscle",
            "-e",
            "normal",
            "--prefix",
            "none",
        ])
        .args(features)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo tree runs");
    assert!(
        out.status.success(),
        "cargo tree failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn crates(tree: &str) -> Vec<String> {
    let mut names: Vec<String> = tree
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_string)
        .collect();
    names.sort();
    names.dedup();
    names
}

const HEAVY: &[&str] = &[
    "plotters",
    "plotters-bitmap",
    "image",
    "ab_glyph",
    "rayon",
    "rayon-core",
    "fs4",
    "rustix",
];

#[test]
fn without_default_features_no_figure_batch_or_lock_crate_is_built() {
    let lean = crates(&tree(&["--no-default-features"]));
    for heavy in HEAVY {
        assert!(
            !lean.iter().any(|c| c == heavy),
            "{heavy} is in the lean tree: {lean:?}"
        );
    }
    assert!(lean.iter().any(|c| c == "serde"), "{lean:?}");
    // The defaults do bring them: the check above can fail.
    let full = crates(&tree(&[]));
    for heavy in ["plotters", "rayon", "fs4"] {
        assert!(full.iter().any(|c| c == heavy), "{heavy}: {full:?}");
    }
}
