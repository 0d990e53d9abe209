//! The reach journal: append-only JSON lines, one per reach start, per iteration, per
//! back-off and per reach end ([`record`]), each with its UTC time and fsynced before the
//! call returns, so a crash loses at most the line being written (a torn last line is
//! reported and skipped by readers, [`read`]).
//!
//! Reach ids ([`ReachId`]) are times, unique across hpd's restarts: one journal holds each
//! id once.

pub mod id;
pub mod read;
pub mod record;
pub mod time;

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

pub use id::{BadReachId, ReachId, ReachIds};
pub use read::{BadLine, FindReach, JournalLog, ReachLog, Stamped};
pub use record::{BackOff, IterationRecord, Line, ReachEnd, ReachStart, Record, Residual};
pub use time::{BadTime, Timestamp};

use crate::DaemonError;

/// An open journal file.
#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    file: File,
    newest_id: Option<ReachId>,
}

impl Journal {
    /// Opens (creating if needed, with its directory) `path` for appending.
    pub fn open(path: &Path) -> Result<Self, DaemonError> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| {
                DaemonError::io(format!("create journal directory {}", dir.display()), e)
            })?;
        }
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| DaemonError::io(format!("open journal {}", path.display()), e))?;
        let mut journal = Journal {
            path: path.to_path_buf(),
            file,
            newest_id: None,
        };
        journal.terminate_torn_line()?;
        let bytes = std::fs::read(path)
            .map_err(|e| DaemonError::io(format!("read journal {}", path.display()), e))?;
        let log = JournalLog::parse(&bytes);
        if let Some(first) = log.bad_lines.first() {
            tracing::warn!(
                journal = %path.display(),
                count = log.bad_lines.len(),
                "the journal has lines that cannot be read (skipped), the first at {first}"
            );
        }
        journal.newest_id = log.newest_id();
        journal.close_interrupted(&log)?;
        Ok(journal)
    }

    /// The newest reach id in the journal when it was opened: new ids come after it.
    pub fn newest_id(&self) -> Option<ReachId> {
        self.newest_id
    }

    /// A reach whose `reach` line has no `reach_end` was cut short by hpd's death (a kill,
    /// a crash, the power): end it in the journal, so every reach in it has an end and says
    /// how it ended. Returns the reach ids so ended.
    fn close_interrupted(&mut self, log: &JournalLog) -> Result<Vec<ReachId>, DaemonError> {
        let open: Vec<ReachId> = log.unended().map(|r| r.reach_id).collect();
        for id in &open {
            tracing::warn!(
                reach_id = %id,
                "the journal had a reach without an end: marked interrupted"
            );
            self.append(Record::ReachEnd(ReachEnd {
                reach_id: *id,
                ok: false,
                interrupted: true,
                code: Some("interrupted".into()),
                error: Some(
                    "hpd stopped during this reach (killed, crashed or powered off): \
                     the arm was not stopped by hpd and may have finished its last move; \
                     look at it before the next reach"
                        .into(),
                ),
                ..Default::default()
            }))?;
        }
        Ok(open)
    }

    /// A crash mid-write can leave a last line without its newline; end it so that the next
    /// record starts on a line of its own.
    fn terminate_torn_line(&mut self) -> Result<(), DaemonError> {
        use std::io::{Read, Seek, SeekFrom};
        let mut f = File::open(&self.path)
            .map_err(|e| DaemonError::io(format!("read journal {}", self.path.display()), e))?;
        let len = f
            .seek(SeekFrom::End(0))
            .map_err(|e| DaemonError::io("seek journal", e))?;
        if len == 0 {
            return Ok(());
        }
        f.seek(SeekFrom::End(-1))
            .map_err(|e| DaemonError::io("seek journal", e))?;
        let mut last = [0u8; 1];
        f.read_exact(&mut last)
            .map_err(|e| DaemonError::io("read journal", e))?;
        if last[0] != b'\n' {
            self.write_line(b"")?;
        }
        Ok(())
    }

    /// The journal's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one record as one line, stamped with the time now, and fsyncs it.
    pub fn append(&mut self, record: Record) -> Result<(), DaemonError> {
        let line = Line {
            time: Some(Timestamp::now()),
            record,
        };
        let line = serde_json::to_vec(&line)
            .map_err(|e| DaemonError::io("encode journal record", std::io::Error::other(e)))?;
        self.write_line(&line)
    }

    fn write_line(&mut self, line: &[u8]) -> Result<(), DaemonError> {
        let mut buf = Vec::with_capacity(line.len() + 1);
        buf.extend_from_slice(line);
        buf.push(b'\n');
        // One write(2) of the whole line: O_APPEND keeps concurrent lines whole.
        self.file.write_all(&buf).map_err(|e| {
            DaemonError::io(format!("append to journal {}", self.path.display()), e)
        })?;
        self.file
            .sync_data()
            .map_err(|e| DaemonError::io(format!("fsync journal {}", self.path.display()), e))
    }
}

/// Reads every whole line of a journal as JSON (torn or garbled lines are skipped); see
/// [`JournalLog`] for the typed records and the lines skipped.
pub fn read_records(path: &Path) -> Result<Vec<serde_json::Value>, DaemonError> {
    let bytes = std::fs::read(path)
        .map_err(|e| DaemonError::io(format!("read journal {}", path.display()), e))?;
    // A line garbled by a crash is skipped, not a reason to refuse the rest.
    Ok(String::from_utf8_lossy(&bytes)
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use record::examples::{end, iteration, start};

    #[test]
    fn records_are_appended_one_per_line_with_their_time_across_reopens() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/journal.jsonl");
        let before = Timestamp::now();
        let ids = ReachIds::after(None);
        let (a, b) = (ids.next(), ids.next());
        let mut j = Journal::open(&path).unwrap();
        assert_eq!(j.newest_id(), None);
        j.append(start(a)).unwrap();
        j.append(iteration(a, 0)).unwrap();
        j.append(end(a)).unwrap();
        drop(j);
        let mut j = Journal::open(&path).unwrap();
        assert_eq!(j.newest_id(), Some(a));
        j.append(start(b)).unwrap();
        let recs = read_records(&path).unwrap();
        assert_eq!(recs.len(), 4);
        assert_eq!(recs[2]["type"], "reach_end");
        for (r, id) in recs.iter().zip([a, a, a, b]) {
            assert_eq!(r["reach_id"], id.to_string());
            let time: Timestamp = r["time"].as_str().unwrap().parse().unwrap();
            assert!(time >= before && time <= Timestamp::now(), "{r}");
        }
    }

    #[test]
    fn a_reach_left_without_an_end_is_ended_as_interrupted_once() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.jsonl");
        let ids = ReachIds::after(None);
        let (a, b) = (ids.next(), ids.next());
        let mut j = Journal::open(&path).unwrap();
        j.append(start(a)).unwrap();
        j.append(end(a)).unwrap();
        j.append(start(b)).unwrap();
        j.append(iteration(b, 0)).unwrap();
        drop(j); // hpd killed here
        drop(Journal::open(&path).unwrap());
        let recs = read_records(&path).unwrap();
        assert_eq!(recs.len(), 5);
        let end = &recs[4];
        assert_eq!(end["type"], "reach_end");
        assert_eq!(end["reach_id"], b.to_string());
        assert_eq!(end["interrupted"], true);
        assert_eq!(end["ok"], false);
        // A second start finds nothing open; the ids after it come after b.
        let j = Journal::open(&path).unwrap();
        assert_eq!(j.newest_id(), Some(b));
        assert!(ReachIds::after(j.newest_id()).next() > b);
        drop(j);
        assert_eq!(read_records(&path).unwrap().len(), 5);
    }

    #[test]
    fn an_old_journals_open_counter_reach_is_ended_under_its_number() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.jsonl");
        std::fs::write(
            &path,
            "{\"type\":\"reach\",\"reach_id\":1,\"target_mm\":[1,2,3],\"resolution_deg\":1.0,\
             \"threshold_mm\":2.9,\"mode\":\"blind\",\"max_iterations\":5,\"stamp_ns\":1}\n",
        )
        .unwrap();
        drop(Journal::open(&path).unwrap());
        let recs = read_records(&path).unwrap();
        assert_eq!(
            (recs.len(), &recs[1]["reach_id"]),
            (2, &serde_json::json!(1))
        );
        assert_eq!(recs[1]["interrupted"], true);
    }

    #[test]
    fn a_torn_last_line_is_terminated_and_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.jsonl");
        std::fs::write(
            &path,
            b"{\"type\":\"reach\",\"id\":1}\n\xff\xfe\n{\"type\":\"itera",
        )
        .unwrap();
        let mut j = Journal::open(&path).unwrap();
        let id = ReachIds::after(None).next();
        j.append(start(id)).unwrap();
        let recs = read_records(&path).unwrap();
        assert_eq!(recs.len(), 2);
        assert_eq!(recs[1]["reach_id"], id.to_string());
        let log = JournalLog::parse(&std::fs::read(&path).unwrap());
        assert_eq!(
            log.bad_lines.iter().map(|b| b.line).collect::<Vec<_>>(),
            [1, 2, 3]
        );
        assert_eq!(log.reaches.len(), 1);
    }
}
