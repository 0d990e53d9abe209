//! `hpreach-sim calib record-mock`: a capture folder recorded straight from the simulated
//! ZED Mini's renderer (see `hp_mock_robot::recording`), in the layout `hpctl calib
//! stereo|handeye|tip` read offline, for trying the calibrations without a cell.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use hp_calib::{BoardSpec, Capture};
use hp_mock_robot::recording::{record, RecordKind};
use serde_json::json;

/// `hpreach-sim calib …`
#[derive(Debug, Subcommand)]
pub enum CalibCommand {
    /// Record a capture folder from the simulated ZED Mini (for trying the calibrations).
    RecordMock(RecordArgs),
}

/// Arguments of `hpreach-sim calib record-mock`.
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// What to record.
    #[arg(value_enum)]
    kind: RecordKind,
    /// Folder to create or fill.
    #[arg(long)]
    dir: PathBuf,
    /// Number of views, frames or poses.
    #[arg(long, default_value_t = 10)]
    views: usize,
    /// Seed of the poses and the noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `hpreach-sim calib …`.
pub fn run(cmd: CalibCommand) -> Result<ExitCode> {
    match cmd {
        CalibCommand::RecordMock(a) => record_mock(a),
    }
}

fn record_mock(args: RecordArgs) -> Result<ExitCode> {
    if args.views == 0 || args.views > 500 {
        bail!("--views {} must be between 1 and 500", args.views);
    }
    let entries = record(args.kind, args.views, args.seed);
    let capture = Capture::write(&args.dir, Some(BoardSpec::default()), entries)
        .with_context(|| format!("recording into {}", args.dir.display()))?;
    if args.json {
        println!(
            "{}",
            json!({"recorded": capture.frames.len(), "dir": args.dir.display().to_string()})
        );
    } else {
        println!(
            "recorded {} entries in {}",
            capture.frames.len(),
            args.dir.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recorded_folder_loads_with_its_entries_and_bad_counts_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let args = |views| RecordArgs {
            kind: RecordKind::Pivot,
            dir: dir.path().join("pv"),
            views,
            seed: 3,
            json: true,
        };
        assert!(record_mock(args(0)).is_err());
        assert!(record_mock(args(501)).is_err());
        assert_eq!(record_mock(args(4)).unwrap(), ExitCode::SUCCESS);
        let loaded = Capture::load(&dir.path().join("pv")).unwrap();
        assert_eq!(loaded.frames.len(), 4);
        assert!(loaded
            .frames
            .iter()
            .all(|f| f.image.is_none() && f.base_from_flange.is_some()));
    }
}
