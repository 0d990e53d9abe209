//! The reach journal: append-only JSON lines, one per reach start, per iteration and per
//! reach end, each fsynced before the call returns, so a crash loses at most the line being
//! written (a torn last line is skipped by readers).

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::DaemonError;

/// An open journal file.
#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    file: File,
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
        };
        journal.terminate_torn_line()?;
        journal.close_interrupted()?;
        Ok(journal)
    }

    /// A reach whose `reach` line has no `reach_end` was cut short by hpd's death (a kill,
    /// a crash, the power): end it in the journal, so every reach in it has an end and says
    /// how it ended. Returns the reach ids so ended.
    fn close_interrupted(&mut self) -> Result<Vec<u64>, DaemonError> {
        let mut open: Vec<u64> = Vec::new();
        for r in read_records(&self.path)? {
            let Some(id) = r.get("reach_id").and_then(serde_json::Value::as_u64) else {
                continue;
            };
            match r.get("type").and_then(serde_json::Value::as_str) {
                Some("reach") => open.push(id),
                Some("reach_end") => open.retain(|o| *o != id),
                _ => {}
            }
        }
        for id in &open {
            tracing::warn!(
                reach_id = id,
                "the journal had a reach without an end: marked interrupted"
            );
            self.append(&serde_json::json!({
                "type": "reach_end", "reach_id": id, "ok": false, "interrupted": true,
                "code": "interrupted",
                "error": "hpd stopped during this reach (killed, crashed or powered off): \
                          the arm was not stopped by hpd and may have finished its last move; \
                          look at it before the next reach",
                "stamp_ns": hp_ipc::now_ns(),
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

    /// Appends one record as one line and fsyncs it.
    pub fn append<T: Serialize>(&mut self, record: &T) -> Result<(), DaemonError> {
        let line = serde_json::to_vec(record)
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

/// Reads every whole record of a journal (torn or garbled lines are skipped).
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
    use serde_json::json;

    #[test]
    fn records_are_appended_one_per_line_across_reopens() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/journal.jsonl");
        let mut j = Journal::open(&path).unwrap();
        j.append(&json!({"type": "reach", "id": 1})).unwrap();
        j.append(&json!({"type": "iteration", "id": 1, "i": 1}))
            .unwrap();
        drop(j);
        let mut j = Journal::open(&path).unwrap();
        j.append(&json!({"type": "reach_end", "id": 1})).unwrap();
        let recs = read_records(&path).unwrap();
        assert_eq!(recs.len(), 3);
        assert_eq!(recs[2]["type"], "reach_end");
    }

    #[test]
    fn a_reach_left_without_an_end_is_ended_as_interrupted_once() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal.jsonl");
        let mut j = Journal::open(&path).unwrap();
        j.append(&json!({"type": "reach", "reach_id": 1})).unwrap();
        j.append(&json!({"type": "reach_end", "reach_id": 1, "ok": true}))
            .unwrap();
        j.append(&json!({"type": "reach", "reach_id": 2})).unwrap();
        j.append(&json!({"type": "iteration", "reach_id": 2}))
            .unwrap();
        drop(j); // hpd killed here
        drop(Journal::open(&path).unwrap());
        let recs = read_records(&path).unwrap();
        assert_eq!(recs.len(), 5);
        let end = &recs[4];
        assert_eq!(end["type"], "reach_end");
        assert_eq!(end["reach_id"], 2);
        assert_eq!(end["interrupted"], true);
        assert_eq!(end["ok"], false);
        // A second start finds nothing open; a new run's reach 1 is its own.
        let mut j = Journal::open(&path).unwrap();
        j.append(&json!({"type": "reach", "reach_id": 1})).unwrap();
        drop(j);
        drop(Journal::open(&path).unwrap());
        let recs = read_records(&path).unwrap();
        assert_eq!(recs.len(), 7);
        assert_eq!(recs[6]["reach_id"], 1);
        assert_eq!(recs[6]["interrupted"], true);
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
        j.append(&json!({"type": "reach", "id": 2})).unwrap();
        let recs = read_records(&path).unwrap();
        assert_eq!(recs.len(), 2);
        assert_eq!(recs[1]["id"], 2);
    }
}
