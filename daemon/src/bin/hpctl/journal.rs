//! `hpctl journal`: the reach journal as a person reads it (or as JSON), straight from the
//! file, so it works while hpd is down: what a reach did after a crash is when it is wanted.

use std::io::ErrorKind;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use hp_daemon::journal::{JournalLog, ReachLog, Residual, Timestamp};
use hp_daemon::{Config, DaemonError, DEFAULT_CONFIG_PATH, DEFAULT_JOURNAL};

/// `hpctl journal`.
#[derive(Debug, Clone, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct JournalArgs {
    #[command(subcommand)]
    pub command: Option<JournalCommand>,
    /// One reach, iteration by iteration: its id, or enough of it to be the only match (its
    /// last four hex digits, or the start of its time).
    #[arg(long, value_name = "ID")]
    pub reach: Option<String>,
    /// How many of the newest reaches to list (without --reach).
    #[arg(long, value_name = "N", default_value_t = 10)]
    pub last: usize,
    /// The journal file; default: journal.path of hpd's configuration.
    #[arg(long, value_name = "PATH")]
    pub file: Option<PathBuf>,
    /// hpd's configuration file, for journal.path; default: /etc/hpreach/hpd.toml if it
    /// exists, else the built-in defaults.
    #[arg(long, value_name = "PATH")]
    pub config: Option<PathBuf>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// What `hpctl journal` does besides listing.
#[derive(Debug, Clone, Subcommand)]
pub enum JournalCommand {
    /// One reach as a picture (PNG or SVG by the extension of --out): its residual per
    /// iteration, measured and predicted, against the threshold, and its time by phase.
    Plot(crate::journal_plot::PlotArgs),
}

/// `hpctl journal`.
pub fn run(args: JournalArgs) -> Result<ExitCode> {
    if let Some(JournalCommand::Plot(plot)) = args.command {
        return crate::journal_plot::run(plot);
    }
    let (path, log) = load(args.file.as_deref(), args.config.as_deref())?;
    let file = path.display().to_string();
    match &args.reach {
        Some(query) => {
            let reach = log.find(query)?;
            if args.json {
                let v = serde_json::json!({"journal": file, "reach": reach, "bad_lines": log.bad_lines});
                println!("{v}");
            } else {
                print!("{}", detail(reach));
            }
        }
        None => {
            let reaches = log.last(args.last);
            if args.json {
                let v = serde_json::json!({"journal": file, "reaches": reaches, "bad_lines": log.bad_lines});
                println!("{v}");
            } else if reaches.is_empty() {
                println!("no reaches in {file}");
            } else {
                print!("{}", summary(reaches));
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The journal `file` names, else hpd's configuration's; read, its bad lines said on
/// stderr.
pub fn load(file: Option<&Path>, config: Option<&Path>) -> Result<(PathBuf, JournalLog)> {
    let path = match file {
        Some(f) => f.to_path_buf(),
        None => journal_path(config)?,
    };
    let log = JournalLog::parse(&read(&path)?);
    const SHOWN: usize = 20;
    for bad in log.bad_lines.iter().take(SHOWN) {
        eprintln!("hpctl: {} {bad}; skipped", path.display());
    }
    if log.bad_lines.len() > SHOWN {
        eprintln!(
            "hpctl: {} has {} more lines that cannot be read; skipped",
            path.display(),
            log.bad_lines.len() - SHOWN
        );
    }
    Ok((path, log))
}

/// `journal.path` of hpd's configuration. The installed one may be readable by hpd alone:
/// then the default path, said on stderr.
fn journal_path(config: Option<&Path>) -> Result<PathBuf> {
    match Config::load(config) {
        Ok((config, _)) => Ok(config.journal.path),
        Err(DaemonError::Io { source, .. })
            if config.is_none() && source.kind() == ErrorKind::PermissionDenied =>
        {
            eprintln!(
                "hpctl: {DEFAULT_CONFIG_PATH} is not readable by you; reading the default \
                 journal {DEFAULT_JOURNAL} (--file names another)"
            );
            Ok(DEFAULT_JOURNAL.into())
        }
        Err(e) => Err(e)
            .context("hpd's configuration (for journal.path; --file names the journal instead)"),
    }
}

/// The file's bytes, or what to do about it.
fn read(path: &Path) -> Result<Vec<u8>> {
    match std::fs::read(path) {
        Ok(b) => Ok(b),
        Err(e) if e.kind() == ErrorKind::NotFound => bail!(
            "no journal at {}: hpd writes it at its first reach (is journal.path right? \
             --config names hpd's configuration, --file the journal itself)",
            path.display()
        ),
        Err(e) if e.kind() == ErrorKind::PermissionDenied => bail!(
            "cannot read the journal {}: permission denied; it is readable by the \
             hpreach-operators group (`sudo usermod -aG hpreach-operators $USER`, then log \
             in again)",
            path.display()
        ),
        Err(e) => Err(e).with_context(|| format!("read the journal {}", path.display())),
    }
}

/// One row per reach.
fn summary(reaches: &[ReachLog]) -> String {
    let rows = reaches
        .iter()
        .map(|r| {
            let start = r.start.as_ref().map(|s| &s.record);
            let end = r.end.as_ref().map(|e| &e.record);
            let started = r
                .start
                .as_ref()
                .and_then(|s| s.time)
                .or(r.reach_id.started());
            vec![
                r.reach_id.to_string(),
                started.map_or("-".into(), day_time),
                start.map_or("-".into(), |s| s.mode.to_string()),
                start.map_or("-".into(), |s| match &s.target {
                    Some(name) => format!("{name} {}", vector(&s.target_mm, 1)),
                    None => vector(&s.target_mm, 1),
                }),
                end.and_then(|e| e.iterations)
                    .map_or("-".into(), |n| n.to_string()),
                end.and_then(|e| e.residual_mm)
                    .map_or("-".into(), |v| format!("{v:.4}")),
                end.and_then(|e| e.residual)
                    .map_or(String::new(), |k| k.to_string()),
                outcome(r),
            ]
        })
        .collect();
    table(
        &[
            ("REACH", Align::Left),
            ("STARTED (UTC)", Align::Left),
            ("MODE", Align::Left),
            ("TARGET (mm)", Align::Left),
            ("ITER", Align::Right),
            ("RESIDUAL (mm)", Align::Right),
            ("", Align::Left),
            ("RESULT", Align::Left),
        ],
        rows,
    )
}

/// How the reach ended, in a few words.
pub fn outcome(r: &ReachLog) -> String {
    match r.end.as_ref().map(|e| &e.record) {
        None => "no end yet (running, or hpd not started since)".into(),
        Some(e) if e.interrupted => "INTERRUPTED: hpd stopped during it".into(),
        Some(e) if e.ok => "reached".into(),
        Some(e) => match (&e.code, &e.not_confirmed) {
            (Some(code), _) => format!("FAILED ({code})"),
            (None, Some(_)) => "NOT confirmed".into(),
            (None, None) => "NOT reached".into(),
        },
    }
}

/// One reach: what was asked, every iteration, how it ended.
fn detail(r: &ReachLog) -> String {
    let mut out = format!("reach {}\n", r.reach_id);
    let mode = r.start.as_ref().map(|s| s.record.mode);
    if let Some(s) = &r.start {
        let st = &s.record;
        let when = s
            .time
            .or(r.reach_id.started())
            .map_or("-".into(), |t| t.to_string());
        let words = match st.mode {
            hp_daemon::robot::Mode::Blind => {
                "blind: every residual is the model's prediction, no camera looked"
            }
            hp_daemon::robot::Mode::Stereo => "stereo: residuals from the camera",
        };
        out += &format!("  started  {when} (line {}), {words}\n", s.line);
        out += &format!(
            "  target   {}{} mm, resolution {}°, threshold {:.3} mm, controller {}, at most {} iterations\n",
            st.target.as_ref().map(|n| format!("{n} ")).unwrap_or_default(),
            vector(&st.target_mm, 3),
            st.resolution_deg,
            st.threshold_mm,
            st.controller,
            st.max_iterations
        );
        if let (Some(q), Some(tip)) = (st.q_start_deg, st.tip_model_mm) {
            out += &format!(
                "  from     q = {} °, tip {} mm (model)\n",
                joints(&q),
                vector(&tip, 3)
            );
        }
    } else {
        out += "  (its reach line is not in the journal)\n";
    }
    if !r.iterations.is_empty() {
        out += "\n";
        let rows = r
            .iterations
            .iter()
            .map(|it| {
                let i = &it.record;
                let kind = i
                    .residual
                    .or(mode.map(Residual::of_mode))
                    .map_or(String::new(), |k| k.to_string());
                let cmd_err = i
                    .q_commanded_deg
                    .zip(i.q_read_deg)
                    .map(|(c, q)| (0..6).map(|j| (c[j] - q[j]).abs()).fold(0.0, f64::max));
                let step = i
                    .q_next_deg
                    .zip(i.q_read_deg)
                    .map(|(n, q)| joints_signed(&std::array::from_fn(|j| n[j] - q[j])));
                vec![
                    i.iteration.to_string(),
                    it.time.map_or("-".into(), time_of_day),
                    format!("{:.4}", i.residual_mm),
                    kind,
                    i.dp_mm.map_or("-".into(), |v| vector_signed(&v)),
                    i.sigma_mm.map_or("-".into(), |s| format!("{s:.4}")),
                    i.q_read_deg.map_or("-".into(), |q| joints(&q)),
                    cmd_err.map_or("-".into(), |e| format!("{e:.4}")),
                    step.unwrap_or_else(|| "-".into()),
                    i.predicted_dp_mm
                        .map(|v| v.iter().map(|x| x * x).sum::<f64>().sqrt())
                        .map_or("-".into(), |n| format!("{n:.4}")),
                ]
            })
            .collect();
        let rows = table(
            &[
                ("IT", Align::Right),
                ("TIME", Align::Left),
                ("RESIDUAL (mm)", Align::Right),
                ("", Align::Left),
                ("Δp = TARGET − TIP (mm)", Align::Left),
                ("σ (mm)", Align::Right),
                ("q READ BACK (°)", Align::Left),
                ("|CMD − READ| (°)", Align::Right),
                ("NEXT STEP (°)", Align::Left),
                ("AFTER IT, MODEL (mm)", Align::Right),
            ],
            rows,
        );
        for row in rows.lines() {
            out += &format!("  {row}\n");
        }
        out += "\n";
    }
    for b in &r.back_offs {
        out += &format!(
            "  back-off after iteration {}: {:.1} mm along the needle ({})\n",
            b.record.iteration, b.record.distance_mm, b.record.reason
        );
    }
    match &r.end {
        None => out += "  no reach_end line: running, or hpd has not started since it stopped\n",
        Some(e) => {
            let end = &e.record;
            let when = e.time.map_or("-".into(), |t| t.to_string());
            let mut line = format!("  ended    {when} (line {}): {}", e.line, outcome(r));
            if let Some(n) = end.iterations {
                line += &format!(" after {n} iterations");
            }
            if let Some(v) = end.residual_mm {
                let kind = end
                    .residual
                    .or(mode.map(Residual::of_mode))
                    .map_or(String::new(), |k| format!(" ({k})"));
                line += &format!(", residual {v:.4} mm{kind}");
            }
            if let Some(s) = end.elapsed_s {
                line += &format!(" in {s:.2} s");
            }
            out += &line;
            out += "\n";
            if let Some(error) = &end.error {
                out += &format!("           {error}\n");
            }
            if let Some(why) = &end.not_confirmed {
                out += &format!("           not confirmed: {why}\n");
            }
            if let (Some(q), Some(tip)) = (end.q_end_deg, end.tip_model_mm) {
                out += &format!(
                    "  at       q = {} °, tip {} mm (model)\n",
                    joints(&q),
                    vector(&tip, 3)
                );
            }
        }
    }
    out
}

/// `2026-12-18 13:45:00.123`.
fn day_time(t: Timestamp) -> String {
    t.to_string().replace('T', " ").trim_end_matches('Z').into()
}

/// `13:45:00.123`.
fn time_of_day(t: Timestamp) -> String {
    let s = t.to_string();
    s.split_once('T')
        .map_or(s.clone(), |(_, t)| t.trim_end_matches('Z').into())
}

fn vector(v: &[f64; 3], decimals: usize) -> String {
    format!("({:.d$}, {:.d$}, {:.d$})", v[0], v[1], v[2], d = decimals)
}

fn vector_signed(v: &[f64; 3]) -> String {
    format!("{:+.3} {:+.3} {:+.3}", v[0], v[1], v[2])
}

fn joints(q: &[f64; 6]) -> String {
    q.iter()
        .map(|v| format!("{v:.3}"))
        .collect::<Vec<_>>()
        .join(" ")
}

fn joints_signed(q: &[f64; 6]) -> String {
    q.iter()
        .map(|v| format!("{v:+.3}"))
        .collect::<Vec<_>>()
        .join(" ")
}

#[derive(Clone, Copy)]
enum Align {
    Left,
    Right,
}

/// Columns padded to their widest cell, two spaces apart.
fn table(headers: &[(&str, Align)], rows: Vec<Vec<String>>) -> String {
    let width = |s: &str| s.chars().count();
    let mut widths: Vec<usize> = headers.iter().map(|(h, _)| width(h)).collect();
    for row in &rows {
        for (w, cell) in widths.iter_mut().zip(row) {
            *w = (*w).max(width(cell));
        }
    }
    let line = |cells: Vec<&str>| {
        let mut s = String::new();
        for (k, ((cell, (_, align)), w)) in cells.iter().zip(headers).zip(&widths).enumerate() {
            let pad = " ".repeat(w - width(cell));
            if k > 0 {
                s += "  ";
            }
            match align {
                Align::Left => {
                    s += cell;
                    s += &pad;
                }
                Align::Right => {
                    s += &pad;
                    s += cell;
                }
            }
        }
        s.trim_end().to_string() + "\n"
    };
    let mut out = line(headers.iter().map(|(h, _)| *h).collect());
    for row in &rows {
        out += &line(row.iter().map(String::as_str).collect());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_table_pads_every_column_to_its_widest_cell() {
        let t = table(
            &[("A", Align::Left), ("NUMBER", Align::Right)],
            vec![
                vec!["long cell".into(), "1".into()],
                vec!["x".into(), "12.5".into()],
            ],
        );
        assert_eq!(
            t,
            "A          NUMBER\nlong cell       1\nx            12.5\n"
        );
    }
}
