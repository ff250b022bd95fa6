//! Sharding a sweep: shard `I` of `N` runs only its share of the points,
//! into its own folder `DIR/shards/I-of-N/` (its own spec copy, journal and
//! `shard.json`), so that shards running at once on a shared `DIR` never
//! write the same file, and each resumes like a whole sweep.
//!
//! The partition is interleaved: every block of `N` consecutive points
//! gives one point to each shard, so shards get similar mixes of cheap and
//! costly points. Within block `b` the assignment is rotated by `b`
//! (point `p` goes to shard `(p + p / N) mod N`): with a plain `p mod N`,
//! a key that cycles with a period dividing `N` would land whole on some
//! shards (the study's protocol alternates I/II, so at `N = 2` one shard
//! would get every costly simulation II).

use super::runner::{prepare_folder, run_journal, PointResult, SweepOptions};
pub use super::spec::spec_hash;
use super::spec::study_spec;
use super::spec::SweepSpec;
use crate::error::{ConfigError, Error};
use crate::output::write_atomic;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

pub use super::runner::SHARDS_DIR;
/// The manifest of a shard folder.
pub const SHARD_MANIFEST: &str = "shard.json";
/// The most shards a sweep may be split into.
pub const MAX_SHARDS: usize = 1_000_000;

/// The shard (0-based) of point `point` among `count` shards.
pub fn shard_of(point: usize, count: usize) -> usize {
    (point % count + (point / count) % count) % count
}

/// One shard of a sweep: `index` of `count`, 0-based.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This shard, `0 <= index < count`.
    pub index: usize,
    /// How many shards the sweep is split into.
    pub count: usize,
}

const SHARD_ALLOWED: &str = "I/N with 0 <= I < N <= 1000000 (e.g. 0/4), `slurm` inside a Slurm job array (I = SLURM_ARRAY_TASK_ID, N = SLURM_ARRAY_TASK_COUNT of an array 0-(N-1)), or slurm/N (I = SLURM_ARRAY_TASK_ID)";

impl Shard {
    /// Shard `index` of `count`, checked.
    pub fn new(index: usize, count: usize) -> Result<Self, ConfigError> {
        if count == 0 || count > MAX_SHARDS || index >= count {
            return Err(ConfigError::new(
                "shard",
                format!("{index}/{count}"),
                SHARD_ALLOWED,
            ));
        }
        Ok(Self { index, count })
    }

    /// Parses `I/N`, `slurm` or `slurm/N`; `env` reads an environment
    /// variable (the Slurm ones for `slurm`).
    pub fn parse(text: &str, env: &dyn Fn(&str) -> Option<String>) -> Result<Self, ConfigError> {
        let bad = |why: String| ConfigError::new("shard", why, SHARD_ALLOWED);
        let number = |what: &str, s: &str| -> Result<usize, ConfigError> {
            s.trim()
                .parse::<usize>()
                .map_err(|_| bad(format!("{text} ({what} = {s:?} is not an integer >= 0)")))
        };
        let (first, count) = match text.split_once('/') {
            Some((first, n)) => (first.trim(), Some(number("N", n)?)),
            None => (text.trim(), None),
        };
        if first != "slurm" {
            let Some(count) = count else {
                return Err(bad(format!("{text} (no /N)")));
            };
            return Self::new(number("I", first)?, count).map_err(|_| bad(text.to_string()));
        }
        let var = |name: &str| -> Result<usize, ConfigError> {
            let value = env(name).ok_or_else(|| {
                bad(format!(
                    "{text} ({name} is not set: this is not a task of a Slurm job array; give --shard I/N outside Slurm)"
                ))
            })?;
            number(name, &value)
        };
        let id = var("SLURM_ARRAY_TASK_ID")?;
        let count = match count {
            Some(n) => n,
            None => {
                let n = var("SLURM_ARRAY_TASK_COUNT")?;
                // A resubmitted subset (--array=1,3) counts 2 tasks but
                // keeps ids 1 and 3: N is then not the task count.
                let min = env("SLURM_ARRAY_TASK_MIN").map(|v| number("SLURM_ARRAY_TASK_MIN", &v));
                let max = env("SLURM_ARRAY_TASK_MAX").map(|v| number("SLURM_ARRAY_TASK_MAX", &v));
                let contiguous = match (min.transpose()?, max.transpose()?) {
                    (Some(lo), Some(hi)) => lo == 0 && hi + 1 == n,
                    (Some(lo), None) => lo == 0,
                    (None, Some(hi)) => hi + 1 == n,
                    (None, None) => true,
                };
                if !contiguous || id >= n {
                    return Err(bad(format!(
                        "{text} (SLURM_ARRAY_TASK_ID = {id}, SLURM_ARRAY_TASK_COUNT = {n}, MIN = {}, MAX = {}: not an array 0-(N-1); for a subset of the shards use --shard slurm/N)",
                        env("SLURM_ARRAY_TASK_MIN").unwrap_or_else(|| "unset".into()),
                        env("SLURM_ARRAY_TASK_MAX").unwrap_or_else(|| "unset".into()),
                    )));
                }
                n
            }
        };
        Self::new(id, count).map_err(|_| {
            bad(format!(
                "{text} (SLURM_ARRAY_TASK_ID = {id} is not below N = {count})"
            ))
        })
    }

    /// Whether point `point` belongs to this shard.
    pub fn contains(&self, point: usize) -> bool {
        shard_of(point, self.count) == self.index
    }

    /// The indices of this shard's points among `total`, in order.
    pub fn points(&self, total: usize) -> Vec<usize> {
        (0..total).filter(|&p| self.contains(p)).collect()
    }

    /// The folder name, `I-of-N`.
    pub fn folder_name(&self) -> String {
        format!("{}-of-{}", self.index, self.count)
    }

    /// This shard's folder in the sweep folder `dir`.
    pub fn folder(&self, dir: &Path) -> PathBuf {
        dir.join(SHARDS_DIR).join(self.folder_name())
    }

    /// Reads a folder name `I-of-N`.
    pub fn from_folder_name(name: &str) -> Option<Self> {
        let (i, n) = name.split_once("-of-")?;
        Self::new(i.parse().ok()?, n.parse().ok()?).ok()
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// What a sharded run is a part of.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum ShardWork {
    /// `massmuscle sweep SPEC`; merged into `sweep.csv`.
    Sweep {
        /// The spec file the shard ran (absolute), if it ran from a file.
        spec_path: Option<String>,
    },
    /// `massmuscle study --masses M`; merged into `study.csv`, Figure S1,
    /// the figures and `report.md`.
    Study {
        /// Point masses of every simulation.
        masses: usize,
    },
}

/// `shard.json`: what a shard folder holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardManifest {
    /// `massmuscle`.
    pub program: String,
    /// The program version that ran the shard.
    pub version: String,
    /// This shard (0-based).
    pub shard: usize,
    /// Number of shards.
    pub shards: usize,
    /// [`spec_hash`] of the spec.
    pub spec_hash: String,
    /// The spec's canonical text ([`SweepSpec::canonical`]).
    pub spec_canonical: String,
    /// Points in the whole sweep.
    pub total_points: usize,
    /// Points of this shard.
    pub points: usize,
    /// Points of this shard in the journal when this manifest was written.
    pub done: usize,
    /// Whether the shard ran to its end.
    pub complete: bool,
    /// Sweep or study.
    pub work: ShardWork,
    /// Worker threads of the last run.
    pub jobs: usize,
    /// Wall time of the last run, s.
    pub wall_seconds: f64,
    /// `SLURM_ARRAY_JOB_ID_SLURM_ARRAY_TASK_ID` when run by Slurm.
    pub slurm_job: Option<String>,
    /// The host that ran it last.
    pub host: Option<String>,
}

/// What [`run_shard`] did.
#[derive(Debug, Clone)]
pub struct ShardReport {
    /// The shard.
    pub shard: Shard,
    /// Its folder.
    pub folder: PathBuf,
    /// Its points' results, in spec order.
    pub results: Vec<PointResult>,
    /// Points of the whole sweep.
    pub total_points: usize,
    /// Points computed in this run.
    pub computed: usize,
    /// Points found already done.
    pub resumed: usize,
    /// Threads used.
    pub jobs: usize,
    /// Wall time of this run, s.
    pub wall_seconds: f64,
}

fn host_name() -> Option<String> {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_string())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .filter(|h| !h.is_empty())
}

fn write_manifest(folder: &Path, m: &ShardManifest) -> Result<(), Error> {
    let text = serde_json::to_string_pretty(m).expect("JSON of plain values") + "\n";
    write_atomic(&folder.join(SHARD_MANIFEST), text.as_bytes())
}

/// Runs (or resumes) shard `shard` of `spec` into `dir/shards/I-of-N/`
/// (`dir` is the sweep's folder, shared by all shards). `opts.force`
/// discards a shard folder of another spec; `opts.table_name` is unused
/// (a shard writes no table: `massmuscle merge` does).
pub fn run_shard(
    spec: &SweepSpec,
    spec_text: &str,
    dir: &Path,
    shard: Shard,
    work: &ShardWork,
    opts: &SweepOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<ShardReport, Error> {
    let start = Instant::now();
    let folder = shard.folder(dir);
    let _lock = prepare_folder(spec, spec_text, &folder, opts.force)?;
    let points = shard.points(spec.points.len()).len();
    let slurm_job = match (
        std::env::var("SLURM_ARRAY_JOB_ID"),
        std::env::var("SLURM_ARRAY_TASK_ID"),
    ) {
        (Ok(job), Ok(task)) => Some(format!("{job}_{task}")),
        _ => std::env::var("SLURM_JOB_ID").ok(),
    };
    let mut manifest = ShardManifest {
        program: "massmuscle".into(),
        version: crate::VERSION.into(),
        shard: shard.index,
        shards: shard.count,
        spec_hash: spec_hash(spec),
        spec_canonical: spec.canonical(),
        total_points: spec.points.len(),
        points,
        done: 0,
        complete: false,
        work: work.clone(),
        jobs: 0,
        wall_seconds: 0.0,
        slurm_job,
        host: host_name(),
    };
    // Written before any point runs, so that a shard killed mid-way is
    // still known to merge (which then names its missing points).
    write_manifest(&folder, &manifest)?;
    let run = run_journal(spec, &folder, &|i| shard.contains(i), opts, progress)?;
    let wall_seconds = start.elapsed().as_secs_f64();
    manifest.done = run.results.len();
    manifest.complete = true;
    manifest.jobs = run.jobs;
    manifest.wall_seconds = wall_seconds;
    write_manifest(&folder, &manifest)?;
    Ok(ShardReport {
        shard,
        folder,
        results: run.results,
        total_points: spec.points.len(),
        computed: run.computed,
        resumed: run.resumed,
        jobs: run.jobs,
        wall_seconds,
    })
}

/// Runs (or resumes) shard `shard` of the study's sweep (N = `masses`)
/// into `dir/shards/I-of-N/`; `massmuscle merge dir` then writes the
/// study's table, figures and report.
pub fn run_study_shard(
    dir: &Path,
    masses: usize,
    shard: Shard,
    opts: &SweepOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<ShardReport, Error> {
    let text = study_spec(masses);
    let spec = SweepSpec::parse(&text)?;
    run_shard(
        &spec,
        &text,
        dir,
        shard,
        &ShardWork::Study { masses },
        opts,
        progress,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn partition_is_exact(total: usize, count: usize) {
        let mut seen = vec![0usize; total];
        let mut sizes = vec![];
        for index in 0..count {
            let shard = Shard::new(index, count).unwrap();
            let points = shard.points(total);
            sizes.push(points.len());
            for p in points {
                seen[p] += 1;
            }
        }
        assert!(
            seen.iter().all(|&s| s == 1),
            "N = {count}, {total} points: {seen:?}"
        );
        // Interleaved: sizes differ by at most one, and each block of N
        // consecutive points gives one point to each shard.
        let (lo, hi) = (sizes.iter().min().unwrap(), sizes.iter().max().unwrap());
        assert!(hi - lo <= 1, "N = {count}: sizes {sizes:?}");
        for block in (0..total).collect::<Vec<_>>().chunks(count) {
            let mut owners: Vec<usize> = block.iter().map(|&p| shard_of(p, count)).collect();
            owners.sort_unstable();
            owners.dedup();
            assert_eq!(owners.len(), block.len(), "N = {count}: block {block:?}");
        }
    }

    #[test]
    fn shards_partition_the_points_exactly_once() {
        for total in [1, 2, 3, 7, 12, 60, 900] {
            for count in [1, 2, 3, 4, 7, 13, total, total + 1, total + 5, 1000] {
                partition_is_exact(total, count);
            }
        }
    }

    #[test]
    fn more_shards_than_points_leaves_some_shards_empty() {
        let sizes: Vec<usize> = (0..7)
            .map(|i| Shard::new(i, 7).unwrap().points(3).len())
            .collect();
        assert_eq!(sizes.iter().sum::<usize>(), 3);
        assert_eq!(sizes.iter().filter(|&&s| s == 0).count(), 4);
    }

    #[test]
    fn a_key_cycling_with_the_shard_count_is_spread_over_the_shards() {
        // The study alternates protocol I/II: with 2 shards each must get
        // both protocols in equal numbers.
        let spec = SweepSpec::parse(crate::study::spec::STUDY_SPEC).unwrap();
        for count in [2, 4, 5, 10] {
            for index in 0..count {
                let shard = Shard::new(index, count).unwrap();
                let points = shard.points(spec.points.len());
                let second = points
                    .iter()
                    .filter(|&&p| {
                        spec.points[p].plan.protocol == crate::config::ProtocolKind::Prestretch
                    })
                    .count();
                let share = second as f64 / points.len() as f64;
                assert!(
                    (share - 0.5).abs() < 0.02,
                    "{shard}: {second} of {}",
                    points.len()
                );
            }
        }
    }

    #[test]
    fn the_partition_is_fixed() {
        // The assignment is part of the on-disk format: shards run by one
        // version must merge with another's.
        let owners: Vec<usize> = (0..12).map(|p| shard_of(p, 4)).collect();
        assert_eq!(owners, [0, 1, 2, 3, 1, 2, 3, 0, 2, 3, 0, 1]);
        assert_eq!(Shard::new(1, 4).unwrap().points(12), [1, 4, 11]);
    }

    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |name| {
            vars.iter()
                .find(|(k, _)| *k == name)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn shards_are_parsed_from_the_flag_or_from_slurm() {
        let none = env(&[]);
        assert_eq!(
            Shard::parse("2/7", &none).unwrap(),
            Shard::new(2, 7).unwrap()
        );
        assert_eq!(
            Shard::parse("0/1", &none).unwrap(),
            Shard::new(0, 1).unwrap()
        );
        let array = [
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_MAX", "3"),
        ];
        assert_eq!(
            Shard::parse("slurm", &env(&array)).unwrap(),
            Shard::new(3, 4).unwrap()
        );
        // A resubmitted subset of the array (--array=1,3).
        let subset = [
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_COUNT", "2"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_MAX", "3"),
        ];
        assert_eq!(
            Shard::parse("slurm/4", &env(&subset)).unwrap(),
            Shard::new(3, 4).unwrap()
        );
        let e = Shard::parse("slurm", &env(&subset))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("slurm/N") && e.contains("SLURM_ARRAY_TASK_COUNT = 2"),
            "{e}"
        );
    }

    #[test]
    fn bad_shards_are_refused_naming_the_value() {
        let none = env(&[]);
        for (text, needle) in [
            ("4/4", "4/4"),
            ("5/4", "5/4"),
            ("0/0", "0/0"),
            ("-1/4", "I = \"-1\""),
            ("1", "no /N"),
            ("a/b", "N = \"b\""),
            ("1/2000000", "1/2000000"),
            ("slurm", "SLURM_ARRAY_TASK_ID is not set"),
            ("slurm/4", "SLURM_ARRAY_TASK_ID is not set"),
        ] {
            let e = Shard::parse(text, &none).unwrap_err();
            assert_eq!(e.field, "shard");
            assert!(e.to_string().contains(needle), "{text}: {e}");
            assert!(e.allowed.contains("0 <= I < N"), "{e}");
        }
        let only_id = [("SLURM_ARRAY_TASK_ID", "0")];
        let e = Shard::parse("slurm", &env(&only_id))
            .unwrap_err()
            .to_string();
        assert!(e.contains("SLURM_ARRAY_TASK_COUNT is not set"), "{e}");
        let beyond = [
            ("SLURM_ARRAY_TASK_ID", "4"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ];
        assert!(Shard::parse("slurm", &env(&beyond)).is_err());
        let e = Shard::parse("slurm/4", &env(&beyond))
            .unwrap_err()
            .to_string();
        assert!(e.contains("not below N = 4"), "{e}");
        let garbage = [
            ("SLURM_ARRAY_TASK_ID", "x"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ];
        let e = Shard::parse("slurm", &env(&garbage))
            .unwrap_err()
            .to_string();
        assert!(e.contains("SLURM_ARRAY_TASK_ID = \"x\""), "{e}");
    }

    #[test]
    fn folder_names_round_trip() {
        let s = Shard::new(3, 12).unwrap();
        assert_eq!(s.folder_name(), "3-of-12");
        assert_eq!(Shard::from_folder_name("3-of-12"), Some(s));
        assert_eq!(Shard::from_folder_name("12-of-12"), None);
        assert_eq!(Shard::from_folder_name("x"), None);
    }

    #[test]
    fn the_spec_hash_tells_specs_apart() {
        let a = SweepSpec::parse("activation = [0.2, 1.0]\n").unwrap();
        let a2 = SweepSpec::parse("# same points\nactivation = [0.2, 1.0]\n").unwrap();
        let b = SweepSpec::parse("activation = [0.3, 1.0]\n").unwrap();
        assert_eq!(spec_hash(&a), spec_hash(&a2));
        assert_ne!(spec_hash(&a), spec_hash(&b));
        assert!(spec_hash(&a).starts_with("fnv1a64:") && spec_hash(&a).len() == 24);
    }
}
