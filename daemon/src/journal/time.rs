//! UTC timestamps of journal lines: RFC 3339 with milliseconds (`2026-12-18T13:45:00.123Z`),
//! which people and scripts both read without a date library; and the civil-date arithmetic
//! the reach ids share with it.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A moment, as milliseconds since the Unix epoch (UTC): what one journal line says it was
/// written at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Timestamp(u64);

/// Why a timestamp (or the time part of a reach id) does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{text:?} is not a UTC time like {example}")]
pub struct BadTime {
    /// What was given.
    pub text: String,
    /// What it should look like.
    pub example: &'static str,
}

impl Timestamp {
    /// The wall clock now; the epoch itself if the clock is set before it.
    pub fn now() -> Self {
        let ms = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis());
        Timestamp(u64::try_from(ms).unwrap_or(u64::MAX))
    }

    /// The moment `ms` milliseconds after the Unix epoch.
    pub const fn from_unix_ms(ms: u64) -> Self {
        Timestamp(ms)
    }

    /// Milliseconds since the Unix epoch.
    pub const fn unix_ms(self) -> u64 {
        self.0
    }

    /// The calendar date and time of day, UTC.
    pub(crate) fn civil(self) -> Civil {
        let ms = self.0;
        let secs = ms / 1000;
        let days = secs / 86_400;
        let s = secs % 86_400;
        let (year, month, day) = civil_from_days(days);
        Civil {
            year,
            month,
            day,
            hour: (s / 3600) as u32,
            minute: (s / 60 % 60) as u32,
            second: (s % 60) as u32,
            milli: (ms % 1000) as u32,
        }
    }

    /// The moment of a calendar date and time of day (UTC); `None` when a field is out of
    /// its range (month 13, February 30, hour 24, before 1970).
    pub(crate) fn from_civil(c: Civil) -> Option<Self> {
        let days_in_month = match c.month {
            1 | 3 | 5 | 7 | 8 | 10 | 12 => 31,
            4 | 6 | 9 | 11 => 30,
            2 if is_leap(c.year) => 29,
            2 => 28,
            _ => return None,
        };
        if c.year < 1970
            || c.day == 0
            || c.day > days_in_month
            || c.hour > 23
            || c.minute > 59
            || c.second > 59
            || c.milli > 999
        {
            return None;
        }
        let days = days_from_civil(c.year, c.month, c.day);
        let secs = days
            .checked_mul(86_400)?
            .checked_add(u64::from(c.hour * 3600 + c.minute * 60 + c.second))?;
        Some(Timestamp(
            secs.checked_mul(1000)?.checked_add(u64::from(c.milli))?,
        ))
    }
}

/// A date and time of day, UTC, field by field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Civil {
    pub year: u64,
    pub month: u32,
    pub day: u32,
    pub hour: u32,
    pub minute: u32,
    pub second: u32,
    pub milli: u32,
}

impl Civil {
    /// `YYYYMMDDTHHMMSS.mmmZ`, the compact form inside reach ids (no separators, so an id
    /// stays one word in a file name or a shell).
    pub(crate) fn compact(&self) -> String {
        format!(
            "{:04}{:02}{:02}T{:02}{:02}{:02}.{:03}Z",
            self.year, self.month, self.day, self.hour, self.minute, self.second, self.milli
        )
    }

    /// The inverse of [`Civil::compact`].
    pub(crate) fn parse_compact(s: &str) -> Option<Civil> {
        if !s.is_ascii() {
            return None;
        }
        let (date, time) = s.split_once('T')?;
        let time = time.strip_suffix('Z')?;
        let (hms, milli) = time.split_once('.')?;
        if date.len() < 8 || hms.len() != 6 || milli.len() != 3 {
            return None;
        }
        let (year, md) = date.split_at(date.len() - 4);
        Some(Civil {
            year: digits(year)?,
            month: digits(&md[..2])? as u32,
            day: digits(&md[2..])? as u32,
            hour: digits(&hms[..2])? as u32,
            minute: digits(&hms[2..4])? as u32,
            second: digits(&hms[4..])? as u32,
            milli: digits(milli)? as u32,
        })
    }
}

/// A run of ASCII digits as a number (no sign, no spaces, not empty).
fn digits(s: &str) -> Option<u64> {
    if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    s.parse().ok()
}

fn is_leap(y: u64) -> bool {
    (y.is_multiple_of(4) && !y.is_multiple_of(100)) || y.is_multiple_of(400)
}

/// Days since 1970-01-01 of a proleptic Gregorian date (H. Hinnant's `days_from_civil`,
/// for dates from 1970 on).
fn days_from_civil(year: u64, month: u32, day: u32) -> u64 {
    let y = if month <= 2 { year - 1 } else { year };
    let era = y / 400;
    let yoe = y - era * 400;
    let m = u64::from(month);
    let doy = (153 * (if m > 2 { m - 3 } else { m + 9 }) + 2) / 5 + u64::from(day) - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The date of a day number since 1970-01-01 (the inverse of [`days_from_civil`]).
fn civil_from_days(days: u64) -> (u64, u32, u32) {
    let z = days + 719_468;
    let era = z / 146_097;
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let year = yoe + era * 400 + u64::from(month <= 2);
    (year, month, day)
}

impl fmt::Display for Timestamp {
    /// RFC 3339, UTC, milliseconds: `2026-12-18T13:45:00.123Z`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let c = self.civil();
        write!(
            f,
            "{:04}-{:02}-{:02}T{:02}:{:02}:{:02}.{:03}Z",
            c.year, c.month, c.day, c.hour, c.minute, c.second, c.milli
        )
    }
}

impl FromStr for Timestamp {
    type Err = BadTime;

    /// What [`Timestamp`]'s `Display` writes; the milliseconds may be left out.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || BadTime {
            text: s.to_string(),
            example: "2026-12-18T13:45:00.123Z",
        };
        let (date, time) = s.split_once('T').ok_or_else(bad)?;
        let time = time.strip_suffix('Z').ok_or_else(bad)?;
        let (hms, milli) = time.split_once('.').unwrap_or((time, "000"));
        let d: Vec<&str> = date.split('-').collect();
        let t: Vec<&str> = hms.split(':').collect();
        if d.len() != 3 || t.len() != 3 || milli.len() != 3 {
            return Err(bad());
        }
        let n = |s: &str, len: usize| {
            if s.len() == len {
                digits(s)
            } else {
                None
            }
        };
        let civil = (|| {
            Some(Civil {
                year: digits(d[0]).filter(|_| d[0].len() >= 4)?,
                month: n(d[1], 2)? as u32,
                day: n(d[2], 2)? as u32,
                hour: n(t[0], 2)? as u32,
                minute: n(t[1], 2)? as u32,
                second: n(t[2], 2)? as u32,
                milli: n(milli, 3)? as u32,
            })
        })()
        .ok_or_else(bad)?;
        Timestamp::from_civil(civil).ok_or_else(bad)
    }
}

impl Serialize for Timestamp {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for Timestamp {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_moments_format_as_rfc_3339_with_milliseconds() {
        assert_eq!(
            Timestamp::from_unix_ms(0).to_string(),
            "1970-01-01T00:00:00.000Z"
        );
        // date -u -d @1797601500 → Fri Dec 18 13:45:00 UTC 2026
        assert_eq!(
            Timestamp::from_unix_ms(1_797_601_500_123).to_string(),
            "2026-12-18T13:45:00.123Z"
        );
        // A leap day, and the last millisecond of a year.
        assert_eq!(
            Timestamp::from_unix_ms(951_782_400_000).to_string(),
            "2000-02-29T00:00:00.000Z"
        );
        assert_eq!(
            Timestamp::from_unix_ms(1_735_689_599_999).to_string(),
            "2024-12-31T23:59:59.999Z"
        );
    }

    #[test]
    fn every_day_of_four_centuries_round_trips() {
        // Day by day over 400 years (one whole Gregorian cycle), at odd times of day.
        for day in 0..146_097u64 {
            let t = Timestamp::from_unix_ms(day * 86_400_000 + (day * 7_919) % 86_400_000);
            let back: Timestamp = t.to_string().parse().unwrap();
            assert_eq!(back, t, "{t}");
            assert_eq!(Timestamp::from_civil(t.civil()), Some(t));
            assert_eq!(Civil::parse_compact(&t.civil().compact()), Some(t.civil()));
        }
    }

    #[test]
    fn malformed_times_are_refused() {
        for s in [
            "",
            "2026-12-18",
            "2026-12-18T13:45:00.123",
            "2026-13-18T13:45:00.123Z",
            "2026-02-29T13:45:00.123Z",
            "2026-12-18T24:00:00.000Z",
            "2026-12-18T13:45:00.12Z",
            "1969-12-31T23:59:59.999Z",
            "2026-12-18T13:45:0a.123Z",
            "+2026-12-18T13:45:00.123Z",
        ] {
            assert!(s.parse::<Timestamp>().is_err(), "{s:?}");
        }
        assert_eq!(
            "2026-12-18T13:45:00Z".parse::<Timestamp>().unwrap(),
            Timestamp::from_unix_ms(1_797_601_500_000)
        );
    }
}
