//! Slurm job scripts: `DIR/sweep.sbatch`, a job array with one task per
//! shard (`--shard slurm/N`), and `DIR/merge.sbatch`, to be submitted with
//! `--dependency=afterok:<array job>`. Submitting them is the caller's (the
//! CLI runs `sbatch`); this module only checks the options, prepares the
//! folder and writes the scripts.

pub use super::merge::MERGE_SBATCH;
use super::merge::{shell_quote, SWEEP_SBATCH};
use super::runner::{prepare_folder, SPEC_COPY};
use super::shard::{Shard, ShardWork, MAX_SHARDS, SHARDS_DIR};
use super::spec::SweepSpec;
use crate::error::{ConfigError, Error};
use crate::output::write_atomic;
use std::path::{Path, PathBuf};

/// Where the jobs' output goes, in the sweep folder.
pub const LOGS_DIR: &str = "logs";
/// The most CPUs per task accepted.
pub const MAX_CPUS_PER_TASK: usize = 4096;

/// What to ask Slurm for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SlurmOptions {
    /// Array tasks, one shard each.
    pub tasks: usize,
    /// `--partition`, if any.
    pub partition: Option<String>,
    /// `--time` of each task (and of the merge job), `[D-]HH:MM:SS`.
    pub time: Option<String>,
    /// `--cpus-per-task`: the worker threads of each shard.
    pub cpus_per_task: usize,
    /// `--mem` of each task, megabytes or with a K, M, G or T suffix.
    pub mem: Option<String>,
}

/// Checks a `--time`: `HH:MM:SS` (hours may exceed 23) or `D-HH:MM:SS`,
/// more than zero; returns the seconds.
pub fn check_time(text: &str) -> Result<u64, ConfigError> {
    let bad = || {
        ConfigError::new(
            "time",
            text,
            "HH:MM:SS or D-HH:MM:SS (minutes and seconds 0-59, hours 0-23 after a day count), more than zero, e.g. 01:30:00",
        )
    };
    let digits = |s: &str| -> Result<u64, ConfigError> {
        if s.is_empty() || s.len() > 6 || !s.bytes().all(|b| b.is_ascii_digit()) {
            return Err(bad());
        }
        s.parse().map_err(|_| bad())
    };
    let (days, clock) = match text.split_once('-') {
        Some((d, rest)) => (Some(digits(d)?), rest),
        None => (None, text),
    };
    let parts: Vec<&str> = clock.split(':').collect();
    let [h, m, s] = parts[..] else {
        return Err(bad());
    };
    if m.len() > 2 || s.len() > 2 {
        return Err(bad());
    }
    let (h, m, s) = (digits(h)?, digits(m)?, digits(s)?);
    if m > 59 || s > 59 || (days.is_some() && h > 23) {
        return Err(bad());
    }
    let total = days.unwrap_or(0) * 86_400 + h * 3600 + m * 60 + s;
    if total == 0 {
        return Err(bad());
    }
    Ok(total)
}

/// Checks a `--mem`: a positive integer of megabytes, or with a suffix
/// K, M, G or T.
pub fn check_mem(text: &str) -> Result<(), ConfigError> {
    let number = text.trim_end_matches(['K', 'M', 'G', 'T']);
    let ok = text.len() - number.len() <= 1
        && !number.is_empty()
        && number.len() <= 12
        && number.bytes().all(|b| b.is_ascii_digit())
        && number.parse::<u64>().is_ok_and(|n| n > 0);
    if ok {
        Ok(())
    } else {
        Err(ConfigError::new(
            "mem",
            text,
            "a positive integer of megabytes, or with a suffix K, M, G or T (e.g. 4000 or 4G)",
        ))
    }
}

/// Checks a `--partition`: one or more names (letters, digits, `_`, `.`,
/// `-`), separated by commas.
pub fn check_partition(text: &str) -> Result<(), ConfigError> {
    let name_ok = |n: &str| {
        !n.is_empty()
            && n.chars()
                .all(|c| c.is_ascii_alphanumeric() || "_.-".contains(c))
    };
    if text.split(',').all(name_ok) {
        Ok(())
    } else {
        Err(ConfigError::new(
            "partition",
            format!("{text:?}"),
            "a partition name (letters, digits, _ . -) or a comma-separated list of them",
        ))
    }
}

impl SlurmOptions {
    /// Checks every option against a sweep of `points` points.
    pub fn check(&self, points: usize) -> Result<(), ConfigError> {
        if self.tasks == 0 || self.tasks > points.min(MAX_SHARDS) {
            return Err(ConfigError::new(
                "tasks",
                self.tasks,
                format!(
                    "an integer from 1 to the number of points of the spec ({points}){}",
                    if points > MAX_SHARDS {
                        format!(" and at most {MAX_SHARDS}")
                    } else {
                        String::new()
                    }
                ),
            ));
        }
        if self.cpus_per_task == 0 || self.cpus_per_task > MAX_CPUS_PER_TASK {
            return Err(ConfigError::new(
                "cpus-per-task",
                self.cpus_per_task,
                format!("an integer from 1 to {MAX_CPUS_PER_TASK}"),
            ));
        }
        if let Some(t) = &self.time {
            check_time(t)?;
        }
        if let Some(m) = &self.mem {
            check_mem(m)?;
        }
        if let Some(p) = &self.partition {
            check_partition(p)?;
        }
        Ok(())
    }
}

/// The two scripts written.
#[derive(Debug, Clone)]
pub struct SlurmScripts {
    /// `DIR/sweep.sbatch`.
    pub sweep: PathBuf,
    /// `DIR/merge.sbatch`.
    pub merge: PathBuf,
    /// The sweep folder (absolute).
    pub dir: PathBuf,
    /// Points of the sweep.
    pub points: usize,
}

/// A path for an `#SBATCH` line, which Slurm does not unquote: no
/// whitespace, quotes, `%` (a filename pattern), `$` or `\`.
fn sbatch_path(field: &str, p: &Path) -> Result<String, ConfigError> {
    let s = p.display().to_string();
    if s.chars()
        .any(|c| c.is_whitespace() || "'\"%$\\`".contains(c))
    {
        return Err(ConfigError::new(
            field,
            format!("{s:?}"),
            "a path without spaces, quotes, %, $ or backslashes (it goes into #SBATCH lines, which Slurm does not unquote)",
        ));
    }
    Ok(s)
}

fn header_lines(opts: &SlurmOptions, cpus: usize) -> String {
    let mut s = format!("#SBATCH --ntasks=1\n#SBATCH --cpus-per-task={cpus}\n");
    if let Some(t) = &opts.time {
        s += &format!("#SBATCH --time={t}\n");
    }
    if let Some(m) = &opts.mem {
        s += &format!("#SBATCH --mem={m}\n");
    }
    if let Some(p) = &opts.partition {
        s += &format!("#SBATCH --partition={p}\n");
    }
    s
}

/// What the jobs run, and from where.
#[derive(Debug, Clone)]
pub struct SlurmJob<'a> {
    /// A sweep or the study.
    pub work: &'a ShardWork,
    /// The absolute path of the `massmuscle` binary the jobs run.
    pub program: &'a Path,
    /// The jobs' working folder (relative paths in the spec are taken
    /// from there).
    pub workdir: &'a Path,
}

/// Prepares `dir` for a Slurm run of `spec` and writes `sweep.sbatch` and
/// `merge.sbatch` into it. A folder holding another spec's results, or
/// shards of another count, is refused unless `force` (which discards
/// them); the same spec and count keep their shards, which then resume.
pub fn write_slurm_scripts(
    spec: &SweepSpec,
    spec_text: &str,
    dir: &Path,
    job: &SlurmJob<'_>,
    opts: &SlurmOptions,
    force: bool,
) -> Result<SlurmScripts, Error> {
    let SlurmJob {
        work,
        program,
        workdir,
    } = *job;
    opts.check(spec.points.len())?;
    let given = std::env::current_dir()
        .map(|d| d.join(dir))
        .unwrap_or_else(|_| dir.to_path_buf());
    sbatch_path("out", &given)?;
    if dir.exists() && !dir.is_dir() {
        return Err(
            ConfigError::new("out", dir.display(), "a folder (this path is a file)").into(),
        );
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let dir = std::fs::canonicalize(dir).map_err(|e| Error::io(dir, e))?;
    let dir_text = sbatch_path("out", &dir)?;
    let workdir_text = sbatch_path("working folder", workdir)?;
    let program_text = shell_quote(&program.display().to_string());

    let shards = dir.join(SHARDS_DIR);
    let other_spec = std::fs::read_to_string(dir.join(SPEC_COPY))
        .ok()
        .is_some_and(|t| SweepSpec::parse(&t).map_or(true, |p| p.canonical() != spec.canonical()));
    if other_spec && force {
        // prepare_folder drops the old journal; the old shards go too.
        let _ = std::fs::remove_dir_all(&shards);
    }
    prepare_folder(spec, spec_text, &dir, force)?;
    // Shards of another count cannot be merged with these.
    let mut others = vec![];
    if let Ok(entries) = std::fs::read_dir(&shards) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if let Some(s) = Shard::from_folder_name(&name) {
                if s.count != opts.tasks {
                    others.push((s.count, e.path()));
                }
            }
        }
    }
    if let Some((count, _)) = others.first() {
        if !force {
            return Err(ConfigError::new(
                "tasks",
                opts.tasks,
                format!(
                    "{count}, the shard count of the shards already in {} (or --force to discard them)",
                    shards.display()
                ),
            )
            .into());
        }
        for (_, p) in &others {
            let _ = std::fs::remove_dir_all(p);
        }
    }
    let logs = dir.join(LOGS_DIR);
    std::fs::create_dir_all(&logs).map_err(|e| Error::io(&logs, e))?;

    let n = opts.tasks;
    let run = match work {
        ShardWork::Sweep { .. } => format!(
            "sweep {}",
            shell_quote(&dir.join(SPEC_COPY).display().to_string())
        ),
        ShardWork::Study { masses } => format!("study --masses {masses}"),
    };
    let version = crate::VERSION;
    let points = spec.points.len();
    let sweep = format!(
        "#!/bin/bash
# massmuscle {version}: a sweep of {points} points as a Slurm job array of {n}
# tasks, one shard each (shard I runs in {dir_text}/{SHARDS_DIR}/I-of-{n}/ and
# resumes there if run again). Submit it, then {MERGE_SBATCH} after it:
#   jid=$(sbatch --parsable {dir_text}/{SWEEP_SBATCH})
#   sbatch --dependency=afterok:${{jid%%;*}} {dir_text}/{MERGE_SBATCH}
# Rerun some shards only (say 1 and 3): sbatch --array=1,3 {dir_text}/{SWEEP_SBATCH}
#SBATCH --job-name=massmuscle-sweep
#SBATCH --array=0-{last}
{header}#SBATCH --chdir={workdir_text}
#SBATCH --output={dir_text}/{LOGS_DIR}/sweep-%A_%a.out
set -eu
exec {program_text} {run} --shard slurm/{n} --jobs \"${{SLURM_CPUS_PER_TASK:-1}}\" --out {dir_q}
",
        last = n - 1,
        header = header_lines(opts, opts.cpus_per_task),
        dir_q = shell_quote(&dir_text),
    );
    let merge = format!(
        "#!/bin/bash
# massmuscle {version}: merges the {n} shards of {dir_text} into the table,
# manifest and figures a local run writes. Submit with
# --dependency=afterok:<job id of {SWEEP_SBATCH}>; it fails (exit 2) and
# names the missing points and the commands to run them if a shard failed.
#SBATCH --job-name=massmuscle-merge
{header}#SBATCH --chdir={workdir_text}
#SBATCH --output={dir_text}/{LOGS_DIR}/merge-%j.out
set -eu
exec {program_text} merge {dir_q}
",
        header = header_lines(opts, 1),
        dir_q = shell_quote(&dir_text),
    );
    let (sweep_path, merge_path) = (dir.join(SWEEP_SBATCH), dir.join(MERGE_SBATCH));
    write_atomic(&sweep_path, sweep.as_bytes())?;
    write_atomic(&merge_path, merge.as_bytes())?;
    #[cfg(unix)]
    for p in [&sweep_path, &merge_path] {
        use std::os::unix::fs::PermissionsExt;
        let _ = std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o755));
    }
    Ok(SlurmScripts {
        sweep: sweep_path,
        merge: merge_path,
        dir,
        points,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_are_checked() {
        assert_eq!(check_time("01:30:00").unwrap(), 5400);
        assert_eq!(check_time("48:00:00").unwrap(), 172_800);
        assert_eq!(check_time("2-03:00:05").unwrap(), 2 * 86_400 + 3 * 3600 + 5);
        assert_eq!(check_time("00:00:01").unwrap(), 1);
        for bad in [
            "",
            "90",
            "1:30",
            "00:00:00",
            "01:60:00",
            "01:00:60",
            "1-24:00:00",
            "a:b:c",
            "-01:00:00",
            "01:00:00:00",
            "1-",
            " 01:00:00",
            "01:-1:00",
            "1.5:00:00",
        ] {
            let e = check_time(bad).unwrap_err();
            assert_eq!(e.field, "time", "{bad}");
            assert!(e.allowed.contains("HH:MM:SS"), "{bad}");
        }
    }

    #[test]
    fn memory_and_partitions_are_checked() {
        for ok in ["4000", "4G", "512M", "1T", "100K"] {
            check_mem(ok).unwrap();
        }
        for bad in ["", "0", "4GB", "G", "-4G", "4 G", "4g", "1.5G"] {
            assert_eq!(check_mem(bad).unwrap_err().field, "mem", "{bad}");
        }
        for ok in ["debug", "gpu_a100", "short,long", "a.b-c"] {
            check_partition(ok).unwrap();
        }
        for bad in ["", "a b", "a,", "a;rm -rf", "x\ny"] {
            assert_eq!(
                check_partition(bad).unwrap_err().field,
                "partition",
                "{bad:?}"
            );
        }
    }

    #[test]
    fn task_and_cpu_counts_are_checked() {
        let opts = SlurmOptions {
            tasks: 4,
            partition: None,
            time: None,
            cpus_per_task: 2,
            mem: None,
        };
        opts.check(10).unwrap();
        opts.check(4).unwrap();
        let e = opts.check(3).unwrap_err();
        assert_eq!(e.field, "tasks");
        assert!(e.allowed.contains("(3)"), "{e}");
        let zero = SlurmOptions {
            tasks: 0,
            ..opts.clone()
        };
        assert_eq!(zero.check(10).unwrap_err().field, "tasks");
        let cpus = SlurmOptions {
            cpus_per_task: 0,
            ..opts.clone()
        };
        assert_eq!(cpus.check(10).unwrap_err().field, "cpus-per-task");
        let time = SlurmOptions {
            time: Some("1h".into()),
            ..opts
        };
        assert_eq!(time.check(10).unwrap_err().field, "time");
    }
}
