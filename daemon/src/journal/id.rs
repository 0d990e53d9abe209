//! Reach ids: unique across hpd's restarts and ordered by start time, so one journal never
//! holds the same id twice and its ids sort the way its reaches ran.
//!
//! An id is one `u64` (what the iceoryx2 step request carries): the start in milliseconds
//! since the Unix epoch in the upper 48 bits (good until the year 10889), and 16 bits that
//! tell apart the ids of one millisecond (random, so that two hpd runs on one journal do not
//! meet even with a clock set back). Written `20261218T134500.123Z-3f2a`: the start, UTC,
//! and the 16 bits in hex.

use std::fmt;
use std::str::FromStr;
use std::sync::atomic::{AtomicU64, Ordering};

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::time::{Civil, Timestamp};

/// Bits below the start time.
const SALT_BITS: u32 = 16;
/// The largest start time an id holds (ms since the epoch).
const MAX_MS: u64 = (1 << (64 - SALT_BITS)) - 1;

/// Which reach. Journals written before these ids hold a counter from 1 instead (restarted
/// at every start of hpd); such an id reads back, and is written, as that number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ReachId(u64);

/// Why a reach id does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{0:?} is not a reach id: one looks like 20261218T134500.123Z-3f2a (hpctl journal lists them)"
)]
pub struct BadReachId(pub String);

impl ReachId {
    /// The id of a start time and the 16 bits that tell apart the ids of its millisecond.
    pub fn new(started: Timestamp, salt: u16) -> Self {
        ReachId((started.unix_ms().min(MAX_MS) << SALT_BITS) | u64::from(salt))
    }

    /// The packed form (what a step request to hp-learner carries).
    pub const fn as_u64(self) -> u64 {
        self.0
    }

    /// When the reach started (to the millisecond); `None` for a counter of an old journal.
    pub fn started(self) -> Option<Timestamp> {
        let ms = self.0 >> SALT_BITS;
        (ms != 0).then(|| Timestamp::from_unix_ms(ms))
    }

    /// The last four hex digits: short, and what a person types to pick the reach out of a
    /// journal (`hpctl journal --reach 3f2a`).
    pub fn salt_hex(self) -> String {
        format!("{:04x}", self.0 & 0xffff)
    }
}

impl Default for ReachId {
    /// 0: an id no reach has (hpd's counters started at 1; its ids are times).
    fn default() -> Self {
        ReachId(0)
    }
}

impl From<u64> for ReachId {
    /// The id of a packed `u64` ([`ReachId::as_u64`]); a small number is an old journal's
    /// counter.
    fn from(v: u64) -> Self {
        ReachId(v)
    }
}

impl fmt::Display for ReachId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.started() {
            Some(t) => write!(f, "{}-{}", t.civil().compact(), self.salt_hex()),
            None => write!(f, "{}", self.0),
        }
    }
}

impl FromStr for ReachId {
    type Err = BadReachId;

    /// What `Display` writes: `20261218T134500.123Z-3f2a`, or an old journal's counter.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || BadReachId(s.to_string());
        if !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit()) {
            return match s.parse::<u64>() {
                Ok(n) if n < 1 << SALT_BITS => Ok(ReachId(n)),
                _ => Err(bad()),
            };
        }
        let (time, salt) = s.rsplit_once('-').ok_or_else(bad)?;
        if salt.len() != 4 || !salt.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(bad());
        }
        let salt = u16::from_str_radix(salt, 16).map_err(|_| bad())?;
        let started = Civil::parse_compact(time)
            .and_then(Timestamp::from_civil)
            .filter(|t| (1..=MAX_MS).contains(&t.unix_ms()))
            .ok_or_else(bad)?;
        Ok(ReachId::new(started, salt))
    }
}

impl Serialize for ReachId {
    /// A string; an old journal's counter stays the number it was.
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self.started() {
            Some(_) => s.collect_str(self),
            None => s.serialize_u64(self.0),
        }
    }
}

impl<'de> Deserialize<'de> for ReachId {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = ReachId;

            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a reach id such as \"20261218T134500.123Z-3f2a\", or a number")
            }

            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<ReachId, E> {
                Ok(ReachId(v))
            }

            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<ReachId, E> {
                v.parse().map_err(E::custom)
            }
        }
        d.deserialize_any(Visitor)
    }
}

/// Hands out reach ids: each one later than every id before it, those already in the
/// journal included, whatever the clock does.
#[derive(Debug)]
pub struct ReachIds {
    last: AtomicU64,
}

impl ReachIds {
    /// Ids after `last`, the newest one the journal holds.
    pub fn after(last: Option<ReachId>) -> Self {
        ReachIds {
            last: AtomicU64::new(last.map_or(0, ReachId::as_u64)),
        }
    }

    /// The next id: now, or just after the last one when the clock stands still or went
    /// back.
    pub fn next(&self) -> ReachId {
        self.next_at(Timestamp::now(), rand::random())
    }

    fn next_at(&self, now: Timestamp, salt: u16) -> ReachId {
        let candidate = ReachId::new(now, salt).as_u64();
        let previous = self
            .last
            .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |last| {
                Some(candidate.max(last.saturating_add(1)))
            })
            .unwrap_or_else(|last| last);
        ReachId(candidate.max(previous.saturating_add(1)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEC_18: Timestamp = Timestamp::from_unix_ms(1_797_601_500_123);

    #[test]
    fn an_id_says_when_its_reach_started_and_round_trips() {
        let id = ReachId::new(DEC_18, 0x3f2a);
        assert_eq!(id.to_string(), "20261218T134500.123Z-3f2a");
        assert_eq!(id.started(), Some(DEC_18));
        assert_eq!(id.to_string().parse::<ReachId>(), Ok(id));
        assert_eq!("20261218T134500.123Z-3F2A".parse::<ReachId>(), Ok(id));
        let json = serde_json::to_string(&id).unwrap();
        assert_eq!(json, "\"20261218T134500.123Z-3f2a\"");
        assert_eq!(serde_json::from_str::<ReachId>(&json).unwrap(), id);
        assert_eq!(ReachId::from(id.as_u64()), id);
    }

    #[test]
    fn an_old_journals_counter_reads_and_writes_as_its_number() {
        let old: ReachId = serde_json::from_str("7").unwrap();
        assert_eq!(old.started(), None);
        assert_eq!(old.to_string(), "7");
        assert_eq!(serde_json::to_string(&old).unwrap(), "7");
        assert_eq!("7".parse::<ReachId>(), Ok(old));
    }

    #[test]
    fn malformed_ids_are_refused() {
        for s in [
            "",
            "x",
            "20261218T134500.123Z",
            "20261218T134500.123Z-3f2",
            "20261218T134500.123Z-3f2ag",
            "20261218T134500.123Z-g000",
            "20261318T134500.123Z-3f2a",
            "20261218T134500Z-3f2a",
            "2026-12-18T13:45:00.123Z-3f2a",
            "99999999999999999999",
            "é0261218T134500.123Z-3f2a",
        ] {
            assert!(s.parse::<ReachId>().is_err(), "{s:?}");
            assert!(
                serde_json::from_value::<ReachId>(serde_json::json!(s)).is_err(),
                "{s:?}"
            );
        }
    }

    #[test]
    fn ids_increase_within_a_millisecond_after_a_restart_and_with_the_clock_set_back() {
        let ids = ReachIds::after(None);
        let a = ids.next_at(DEC_18, 0x9000);
        // Same millisecond, a smaller salt: still after it.
        let b = ids.next_at(DEC_18, 0x0001);
        assert!(b > a, "{a} {b}");
        // A restart on the same journal with the clock set back an hour.
        let ids = ReachIds::after(Some(b));
        let earlier = Timestamp::from_unix_ms(DEC_18.unix_ms() - 3_600_000);
        let c = ids.next_at(earlier, 0);
        assert!(c > b, "{b} {c}");
        // With the clock right, the id says when.
        let later = Timestamp::from_unix_ms(DEC_18.unix_ms() + 1000);
        let d = ids.next_at(later, 5);
        assert_eq!(d, ReachId::new(later, 5));
        let live = ReachIds::after(None);
        assert!(live.next() < live.next());
    }
}
