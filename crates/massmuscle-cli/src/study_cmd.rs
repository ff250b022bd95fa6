//! `massmuscle study` and `massmuscle sweep` (argument parsing only).

use clap::Args;
use massmuscle::Error;
use std::path::PathBuf;

/// Arguments of `massmuscle study`.
#[derive(Args)]
pub struct StudyArgs {
    /// Output folder.
    #[arg(long, default_value = "massmuscle-study")]
    out: PathBuf,
}

/// Arguments of `massmuscle sweep`.
#[derive(Args)]
pub struct SweepArgs {
    /// The sweep spec (TOML).
    spec: PathBuf,
}

pub fn study(_args: &StudyArgs) -> Result<(), Error> {
    Err(Error::Other("not yet".into()))
}

pub fn sweep(_args: &SweepArgs) -> Result<(), Error> {
    Err(Error::Other("not yet".into()))
}
