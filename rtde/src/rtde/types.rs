//! RTDE data types, the type strings of setup replies, and values.

use crate::error::{Error, Result};
use crate::wire::{put_f64, put_i32, put_u32, put_u64};

/// An RTDE data type as named in setup replies ([PY] `serialize.py`, URCL `bin_parser.h`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RtdeType {
    /// `BOOL`, 1 byte, nonzero = true.
    Bool,
    /// `UINT8`, 1 byte.
    Uint8,
    /// `UINT32`, 4 bytes.
    Uint32,
    /// `UINT64`, 8 bytes.
    Uint64,
    /// `INT32`, 4 bytes.
    Int32,
    /// `DOUBLE`, 8 bytes IEEE-754.
    Double,
    /// `VECTOR3D`, 3 doubles.
    Vector3d,
    /// `VECTOR6D`, 6 doubles.
    Vector6d,
    /// `VECTOR6INT32`, 6 × i32.
    Vector6Int32,
    /// `VECTOR6UINT32`, 6 × u32.
    Vector6Uint32,
}

impl RtdeType {
    /// All types.
    pub const ALL: [RtdeType; 10] = [
        Self::Bool,
        Self::Uint8,
        Self::Uint32,
        Self::Uint64,
        Self::Int32,
        Self::Double,
        Self::Vector3d,
        Self::Vector6d,
        Self::Vector6Int32,
        Self::Vector6Uint32,
    ];

    /// Bytes on the wire.
    pub const fn size(self) -> usize {
        match self {
            Self::Bool | Self::Uint8 => 1,
            Self::Uint32 | Self::Int32 => 4,
            Self::Uint64 | Self::Double => 8,
            Self::Vector3d | Self::Vector6Int32 | Self::Vector6Uint32 => 24,
            Self::Vector6d => 48,
        }
    }

    /// The type string of setup replies.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Bool => "BOOL",
            Self::Uint8 => "UINT8",
            Self::Uint32 => "UINT32",
            Self::Uint64 => "UINT64",
            Self::Int32 => "INT32",
            Self::Double => "DOUBLE",
            Self::Vector3d => "VECTOR3D",
            Self::Vector6d => "VECTOR6D",
            Self::Vector6Int32 => "VECTOR6INT32",
            Self::Vector6Uint32 => "VECTOR6UINT32",
        }
    }

    /// Parses a type string; `None` when it is not an RTDE type.
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.as_str() == s)
    }

    /// A zero value of this type.
    pub const fn zero(self) -> Value {
        match self {
            Self::Bool => Value::Bool(false),
            Self::Uint8 => Value::Uint8(0),
            Self::Uint32 => Value::Uint32(0),
            Self::Uint64 => Value::Uint64(0),
            Self::Int32 => Value::Int32(0),
            Self::Double => Value::Double(0.0),
            Self::Vector3d => Value::Vector3d([0.0; 3]),
            Self::Vector6d => Value::Vector6d([0.0; 6]),
            Self::Vector6Int32 => Value::Vector6Int32([0; 6]),
            Self::Vector6Uint32 => Value::Vector6Uint32([0; 6]),
        }
    }

    /// Decodes one value from exactly `self.size()` bytes (the caller checked the length).
    #[inline(always)]
    pub(crate) fn decode_exact(self, b: &[u8]) -> Value {
        #[inline(always)]
        fn a4(b: &[u8]) -> [u8; 4] {
            let mut a = [0u8; 4];
            a.copy_from_slice(&b[..4]);
            a
        }
        #[inline(always)]
        fn a8(b: &[u8]) -> [u8; 8] {
            let mut a = [0u8; 8];
            a.copy_from_slice(&b[..8]);
            a
        }
        fn f64s<const N: usize>(b: &[u8]) -> [f64; N] {
            let mut v = [0.0; N];
            for (x, c) in v.iter_mut().zip(b.chunks_exact(8)) {
                *x = f64::from_be_bytes(a8(c));
            }
            v
        }
        match self {
            Self::Bool => Value::Bool(b[0] != 0),
            Self::Uint8 => Value::Uint8(b[0]),
            Self::Uint32 => Value::Uint32(u32::from_be_bytes(a4(b))),
            Self::Uint64 => Value::Uint64(u64::from_be_bytes(a8(b))),
            Self::Int32 => Value::Int32(i32::from_be_bytes(a4(b))),
            Self::Double => Value::Double(f64::from_be_bytes(a8(b))),
            Self::Vector3d => Value::Vector3d(f64s::<3>(b)),
            Self::Vector6d => Value::Vector6d(f64s::<6>(b)),
            Self::Vector6Int32 => {
                let mut v = [0; 6];
                for (x, c) in v.iter_mut().zip(b.chunks_exact(4)) {
                    *x = i32::from_be_bytes(a4(c));
                }
                Value::Vector6Int32(v)
            }
            Self::Vector6Uint32 => {
                let mut v = [0; 6];
                for (x, c) in v.iter_mut().zip(b.chunks_exact(4)) {
                    *x = u32::from_be_bytes(a4(c));
                }
                Value::Vector6Uint32(v)
            }
        }
    }
}

impl std::fmt::Display for RtdeType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One entry of a setup reply: a type, or the controller's `NOT_FOUND` / `IN_USE`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FieldStatus {
    /// The field exists and has this type.
    Type(RtdeType),
    /// `NOT_FOUND`: the controller does not know the name (unknown or version-gated).
    NotFound,
    /// `IN_USE`: an input already controlled by another RTDE client.
    InUse,
}

impl FieldStatus {
    /// The string on the wire.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Type(t) => t.as_str(),
            Self::NotFound => "NOT_FOUND",
            Self::InUse => "IN_USE",
        }
    }

    /// Parses a reply entry.
    pub fn from_name(s: &str) -> Result<Self> {
        match s {
            "NOT_FOUND" => Ok(Self::NotFound),
            "IN_USE" => Ok(Self::InUse),
            _ => RtdeType::from_name(s)
                .map(Self::Type)
                .ok_or_else(|| Error::UnknownType {
                    text: s.to_string(),
                    field: String::new(),
                }),
        }
    }
}

/// One value of a recipe field. `Copy` and fixed-size, so a caller's `[Value; N]` or
/// `Vec<Value>` can be refilled from every data package without allocating.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// `BOOL`.
    Bool(bool),
    /// `UINT8`.
    Uint8(u8),
    /// `UINT32`.
    Uint32(u32),
    /// `UINT64`.
    Uint64(u64),
    /// `INT32`.
    Int32(i32),
    /// `DOUBLE`.
    Double(f64),
    /// `VECTOR3D`.
    Vector3d([f64; 3]),
    /// `VECTOR6D`.
    Vector6d([f64; 6]),
    /// `VECTOR6INT32`.
    Vector6Int32([i32; 6]),
    /// `VECTOR6UINT32`.
    Vector6Uint32([u32; 6]),
}

impl Default for Value {
    fn default() -> Self {
        Value::Double(0.0)
    }
}

impl Value {
    /// The value's type.
    pub const fn rtde_type(&self) -> RtdeType {
        match self {
            Value::Bool(_) => RtdeType::Bool,
            Value::Uint8(_) => RtdeType::Uint8,
            Value::Uint32(_) => RtdeType::Uint32,
            Value::Uint64(_) => RtdeType::Uint64,
            Value::Int32(_) => RtdeType::Int32,
            Value::Double(_) => RtdeType::Double,
            Value::Vector3d(_) => RtdeType::Vector3d,
            Value::Vector6d(_) => RtdeType::Vector6d,
            Value::Vector6Int32(_) => RtdeType::Vector6Int32,
            Value::Vector6Uint32(_) => RtdeType::Vector6Uint32,
        }
    }

    /// Appends the value's wire bytes.
    pub(crate) fn write(&self, out: &mut Vec<u8>) {
        match *self {
            Value::Bool(b) => out.push(b as u8),
            Value::Uint8(v) => out.push(v),
            Value::Uint32(v) => put_u32(out, v),
            Value::Uint64(v) => put_u64(out, v),
            Value::Int32(v) => put_i32(out, v),
            Value::Double(v) => put_f64(out, v),
            Value::Vector3d(v) => v.iter().for_each(|x| put_f64(out, *x)),
            Value::Vector6d(v) => v.iter().for_each(|x| put_f64(out, *x)),
            Value::Vector6Int32(v) => v.iter().for_each(|x| put_i32(out, *x)),
            Value::Vector6Uint32(v) => v.iter().for_each(|x| put_u32(out, *x)),
        }
    }

    /// A `DOUBLE` as f64; integers widen; `None` for vectors.
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Value::Double(v) => Some(v),
            Value::Int32(v) => Some(v as f64),
            Value::Uint32(v) => Some(v as f64),
            Value::Uint64(v) => Some(v as f64),
            Value::Uint8(v) => Some(v as f64),
            Value::Bool(b) => Some(b as u8 as f64),
            _ => None,
        }
    }

    /// An integer field as i64 (`BOOL`, `UINT8`, `UINT32`, `UINT64` ≤ i64::MAX, `INT32`).
    pub fn as_i64(&self) -> Option<i64> {
        match *self {
            Value::Bool(b) => Some(b as i64),
            Value::Uint8(v) => Some(v as i64),
            Value::Uint32(v) => Some(v as i64),
            Value::Uint64(v) => i64::try_from(v).ok(),
            Value::Int32(v) => Some(v as i64),
            _ => None,
        }
    }

    /// A `VECTOR6D` (joint angles, poses, ...).
    pub fn as_vector6d(&self) -> Option<[f64; 6]> {
        match *self {
            Value::Vector6d(v) => Some(v),
            _ => None,
        }
    }

    /// A `VECTOR3D`.
    pub fn as_vector3d(&self) -> Option<[f64; 3]> {
        match *self {
            Value::Vector3d(v) => Some(v),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_strings_round_trip_and_sizes() {
        for t in RtdeType::ALL {
            assert_eq!(RtdeType::from_name(t.as_str()), Some(t));
            assert_eq!(
                FieldStatus::from_name(t.as_str()).unwrap(),
                FieldStatus::Type(t)
            );
            let mut out = Vec::new();
            t.zero().write(&mut out);
            assert_eq!(out.len(), t.size(), "{t}");
        }
        assert_eq!(
            FieldStatus::from_name("NOT_FOUND").unwrap(),
            FieldStatus::NotFound
        );
        assert_eq!(
            FieldStatus::from_name("IN_USE").unwrap(),
            FieldStatus::InUse
        );
        assert!(matches!(
            FieldStatus::from_name("STRING"),
            Err(Error::UnknownType { text, .. }) if text == "STRING"
        ));
    }
}
