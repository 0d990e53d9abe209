//! Reading a journal back, reach by reach: what hpd does at start (to end interrupted
//! reaches and to continue after the newest id) and what `hpctl journal` prints.
//!
//! A line that cannot be read (garbled by a crash, cut short by the power, written by
//! something else) is reported with its line number and skipped: the rest is still read.

use serde::Serialize;

use super::id::ReachId;
use super::record::{BackOff, IterationRecord, Line, ReachEnd, ReachStart, Record};
use super::time::Timestamp;

/// One record read back, with when and where it was written.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stamped<T> {
    /// The line's time, when it has one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time: Option<Timestamp>,
    /// Its line number in the file, from 1.
    pub line: usize,
    /// The record.
    #[serde(flatten)]
    pub record: T,
}

/// One reach's lines.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReachLog {
    /// The reach.
    pub reach_id: ReachId,
    /// Its `reach` line; `None` when the journal holds only later lines of it.
    pub start: Option<Stamped<ReachStart>>,
    /// Its `iteration` lines, in order.
    pub iterations: Vec<Stamped<IterationRecord>>,
    /// Its `back_off` lines.
    pub back_offs: Vec<Stamped<BackOff>>,
    /// Its `reach_end` line; `None` while it runs (or until the next start of hpd ends it
    /// as interrupted).
    pub end: Option<Stamped<ReachEnd>>,
}

impl ReachLog {
    fn new(reach_id: ReachId) -> Self {
        ReachLog {
            reach_id,
            start: None,
            iterations: Vec::new(),
            back_offs: Vec::new(),
            end: None,
        }
    }
}

/// A line that could not be read.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct BadLine {
    /// Its number, from 1.
    pub line: usize,
    /// What is wrong with it.
    pub error: String,
}

impl std::fmt::Display for BadLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "line {}: {}", self.line, self.error)
    }
}

/// A journal read back.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct JournalLog {
    /// The reaches, in the order they started.
    pub reaches: Vec<ReachLog>,
    /// The lines skipped.
    pub bad_lines: Vec<BadLine>,
}

/// Why `--reach` names no one reach.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FindReach {
    /// No reach's id is it, starts or ends with it.
    #[error("no reach {query} in the journal (`hpctl journal` lists the last ones)")]
    NotFound {
        /// What was asked for.
        query: String,
    },
    /// More than one reach matches.
    #[error("{} reaches match {query}: {}; give more of the id", .matches.len(), .matches.iter().map(ToString::to_string).collect::<Vec<_>>().join(", "))]
    Ambiguous {
        /// What was asked for.
        query: String,
        /// Their ids.
        matches: Vec<ReachId>,
    },
}

impl JournalLog {
    /// Reads a journal's bytes.
    pub fn parse(bytes: &[u8]) -> Self {
        let mut log = JournalLog::default();
        let torn = !bytes.is_empty() && !bytes.ends_with(b"\n");
        let lines: Vec<&[u8]> = bytes.split(|b| *b == b'\n').collect();
        let last = lines.len();
        for (i, raw) in lines.into_iter().enumerate() {
            let number = i + 1;
            if raw.iter().all(u8::is_ascii_whitespace) {
                continue;
            }
            let parsed = std::str::from_utf8(raw)
                .map_err(|e| format!("not UTF-8 text ({e})"))
                .and_then(|text| serde_json::from_str::<Line>(text).map_err(|e| e.to_string()));
            match parsed {
                Ok(line) => log.add(number, line),
                Err(error) => log.bad_lines.push(BadLine {
                    line: number,
                    error: if torn && number == last {
                        format!("cut short (the file ends inside it): {error}")
                    } else {
                        format!("not a journal record: {error}")
                    },
                }),
            }
        }
        log
    }

    fn add(&mut self, number: usize, line: Line) {
        let id = line.record.reach_id();
        let time = line.time;
        fn stamp<T>(time: Option<Timestamp>, line: usize, record: T) -> Stamped<T> {
            Stamped { time, line, record }
        }
        if let Record::Reach(start) = line.record {
            let mut log = ReachLog::new(id);
            log.start = Some(stamp(time, number, start));
            self.reaches.push(log);
            return;
        }
        // The latest reach of that id still open: an old journal's counter ids repeat.
        let at = match self
            .reaches
            .iter()
            .rposition(|r| r.reach_id == id && r.end.is_none())
        {
            Some(at) => at,
            None => {
                self.reaches.push(ReachLog::new(id));
                self.reaches.len() - 1
            }
        };
        let log = &mut self.reaches[at];
        match line.record {
            Record::Iteration(r) => log.iterations.push(stamp(time, number, r)),
            Record::BackOff(r) => log.back_offs.push(stamp(time, number, r)),
            Record::ReachEnd(r) => log.end = Some(stamp(time, number, r)),
            Record::Reach(_) => {}
        }
    }

    /// The newest `n` reaches, oldest first.
    pub fn last(&self, n: usize) -> &[ReachLog] {
        &self.reaches[self.reaches.len().saturating_sub(n)..]
    }

    /// The reach a person names: its whole id, or enough of its start or its end to be the
    /// only one (`3f2a`, `20261218T1345`).
    pub fn find(&self, query: &str) -> Result<&ReachLog, FindReach> {
        let exact: Vec<&ReachLog> = match query.parse::<ReachId>() {
            Ok(id) => self.reaches.iter().filter(|r| r.reach_id == id).collect(),
            Err(_) => Vec::new(),
        };
        let candidates = if exact.is_empty() {
            self.reaches
                .iter()
                .filter(|r| {
                    let s = r.reach_id.to_string();
                    !query.is_empty()
                        && r.reach_id.started().is_some()
                        && (s.starts_with(query) || s.ends_with(query))
                })
                .collect()
        } else {
            exact
        };
        match candidates.as_slice() {
            [one] => Ok(one),
            [] => Err(FindReach::NotFound {
                query: query.to_string(),
            }),
            many => Err(FindReach::Ambiguous {
                query: query.to_string(),
                matches: many.iter().map(|r| r.reach_id).collect(),
            }),
        }
    }

    /// The reaches with a `reach` line and no `reach_end`.
    pub fn unended(&self) -> impl Iterator<Item = &ReachLog> {
        self.reaches
            .iter()
            .filter(|r| r.start.is_some() && r.end.is_none())
    }

    /// The newest id the journal holds.
    pub fn newest_id(&self) -> Option<ReachId> {
        self.reaches.iter().map(|r| r.reach_id).max()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::journal::record::examples::{end, iteration, start};

    fn id(salt: u16) -> ReachId {
        ReachId::new(Timestamp::from_unix_ms(1_797_601_500_123), salt)
    }

    fn line(record: Record) -> String {
        let mut s = serde_json::to_string(&Line {
            time: Some(Timestamp::from_unix_ms(1_797_601_501_000)),
            record,
        })
        .unwrap();
        s.push('\n');
        s
    }

    #[test]
    fn garbled_and_truncated_lines_are_reported_by_number_and_the_rest_read() {
        let mut text = String::new();
        text += &line(start(id(1)));
        text += &line(iteration(id(1), 0));
        text += "{\"type\":\"iteration\",\"reach_id\":garbage}\n";
        text += &line(iteration(id(1), 1));
        text += &line(end(id(1)));
        text += &line(start(id(2)));
        let mut bytes = text.into_bytes();
        bytes.extend_from_slice(b"\xff\xfe\n");
        bytes.extend_from_slice(line(iteration(id(2), 0)).as_bytes());
        let cut = line(iteration(id(2), 1));
        bytes.extend_from_slice(&cut.as_bytes()[..cut.len() / 2]);
        let log = JournalLog::parse(&bytes);
        assert_eq!(
            log.bad_lines.iter().map(|b| b.line).collect::<Vec<_>>(),
            [3, 7, 9]
        );
        assert!(log.bad_lines[2].error.contains("cut short"), "{log:?}");
        assert!(log.bad_lines[1].error.contains("UTF-8"), "{log:?}");
        assert_eq!(log.reaches.len(), 2);
        let first = &log.reaches[0];
        assert_eq!(first.iterations.len(), 2);
        assert_eq!(first.iterations[1].line, 4);
        assert!(first.end.is_some());
        let second = &log.reaches[1];
        assert_eq!((second.iterations.len(), second.end.is_none()), (1, true));
        assert_eq!(log.unended().count(), 1);
        assert_eq!(log.newest_id(), Some(id(2)));
    }

    #[test]
    fn an_old_journals_repeated_counter_ids_are_separate_reaches() {
        let one = ReachId::from(1);
        let text = [
            line(start(one)),
            line(iteration(one, 0)),
            line(end(one)),
            line(start(one)),
            line(iteration(one, 0)),
            line(iteration(one, 1)),
        ]
        .concat();
        let log = JournalLog::parse(text.as_bytes());
        assert_eq!(log.reaches.len(), 2);
        assert_eq!(log.reaches[1].iterations.len(), 2);
        assert!(log.bad_lines.is_empty());
        assert!(matches!(log.find("1"), Err(FindReach::Ambiguous { .. })));
    }

    #[test]
    fn a_reach_is_found_by_its_id_or_a_unique_part_of_it() {
        let text = [line(start(id(0x3f2a))), line(start(id(0x1234)))].concat();
        let log = JournalLog::parse(text.as_bytes());
        let full = id(0x3f2a).to_string();
        assert_eq!(log.find(&full).unwrap().reach_id, id(0x3f2a));
        assert_eq!(log.find("3f2a").unwrap().reach_id, id(0x3f2a));
        assert!(matches!(
            log.find("20261218T1345"),
            Err(FindReach::Ambiguous { matches, .. }) if matches.len() == 2
        ));
        assert!(matches!(log.find("beef"), Err(FindReach::NotFound { .. })));
        assert!(matches!(log.find(""), Err(FindReach::NotFound { .. })));
        assert_eq!(log.last(1)[0].reach_id, id(0x1234));
        assert_eq!(log.last(5).len(), 2);
    }
}
