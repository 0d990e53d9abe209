//! `'O'` CONTROL_PACKAGE_SETUP_OUTPUTS: which fields the controller streams, and how often.
//!
//! # Format
//! ```text
//! request v1: names (comma-separated)
//! request v2: f64 frequency | names
//! reply   v1: types (comma-separated, one per name, NOT_FOUND for unknown names)
//! reply   v2: u8 output_recipe_id | types
//! ```

use super::header::{write_package, PackageType};
use super::protocol_version::ProtocolVersion;
use super::recipe::{join_names, split_names};
use super::types::FieldStatus;
use crate::error::{Error, Result};
use crate::wire::{put_f64, Reader};

/// Client → controller: the output recipe. `frequency` is `Some` in v2, `None` in v1.
#[derive(Debug, Clone, PartialEq)]
pub struct SetupOutputs {
    /// Output frequency in Hz (v2 only).
    pub frequency: Option<f64>,
    /// Field names in order.
    pub names: Vec<String>,
}

impl SetupOutputs {
    /// Appends the whole package (v2 layout when a frequency is given).
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        write_package(out, PackageType::SetupOutputs as u8, |o| {
            if let Some(f) = self.frequency {
                put_f64(o, f);
            }
            o.extend_from_slice(join_names(&self.names).as_bytes());
            Ok(())
        })
    }

    /// Parses the payload; empty names (a trailing comma) are dropped.
    pub fn decode(payload: &[u8], version: ProtocolVersion) -> Result<Self> {
        let mut r = Reader::new(payload);
        let frequency = match version {
            ProtocolVersion::V1 => None,
            ProtocolVersion::V2 => Some(r.f64("CONTROL_PACKAGE_SETUP_OUTPUTS frequency")?),
        };
        Ok(Self {
            frequency,
            names: split_names(r.rest()),
        })
    }
}

/// Controller → client: one type (or NOT_FOUND) per requested name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SetupOutputsReply {
    /// The output recipe id (v2 only).
    pub recipe_id: Option<u8>,
    /// One entry per requested name, in order.
    pub types: Vec<FieldStatus>,
}

impl SetupOutputsReply {
    /// Appends the whole package (v2 layout when a recipe id is given).
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        write_package(out, PackageType::SetupOutputs as u8, |o| {
            if let Some(id) = self.recipe_id {
                o.push(id);
            }
            write_types(&self.types, o);
            Ok(())
        })
    }

    /// Parses the payload.
    pub fn decode(payload: &[u8], version: ProtocolVersion) -> Result<Self> {
        let mut r = Reader::new(payload);
        let recipe_id = match version {
            ProtocolVersion::V1 => None,
            ProtocolVersion::V2 => Some(r.u8("CONTROL_PACKAGE_SETUP_OUTPUTS recipe id")?),
        };
        Ok(Self {
            recipe_id,
            types: parse_types(r.rest())?,
        })
    }
}

pub(crate) fn write_types(types: &[FieldStatus], out: &mut Vec<u8>) {
    for (i, t) in types.iter().enumerate() {
        if i > 0 {
            out.push(b',');
        }
        out.extend_from_slice(t.as_str().as_bytes());
    }
}

pub(crate) fn parse_types(bytes: &[u8]) -> Result<Vec<FieldStatus>> {
    split_names(bytes)
        .iter()
        .map(|s| FieldStatus::from_name(s))
        .collect::<Result<Vec<_>, Error>>()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rtde::types::RtdeType;

    #[test]
    fn golden_bytes_of_ur_rtde_with_trailing_comma() {
        // ur_rtde at 500 Hz: f64 500.0 = 40 7F 40 00 .., names end with a comma.
        let mut pkg = vec![0x00, 0x00, 0x4F, 0x40, 0x7F, 0x40, 0, 0, 0, 0, 0];
        pkg.extend_from_slice(b"timestamp,actual_q,");
        let n = pkg.len() as u8;
        pkg[1] = n;
        let (frame, used) = crate::rtde::header::parse(&pkg).unwrap();
        assert_eq!(used, pkg.len());
        let o = SetupOutputs::decode(frame.payload, ProtocolVersion::V2).unwrap();
        assert_eq!(o.frequency, Some(500.0));
        assert_eq!(o.names, vec!["timestamp", "actual_q"]);
        // We send no trailing comma, as [PY] and URCL do.
        let mut out = Vec::new();
        o.encode(&mut out).unwrap();
        assert_eq!(&out[3..11], &pkg[3..11]);
        assert_eq!(&out[11..], b"timestamp,actual_q");
        assert_eq!(out[1] as usize, out.len());
        // 125 Hz starts 40 5F 40.
        assert_eq!(&125.0f64.to_be_bytes()[..3], &[0x40, 0x5F, 0x40]);
    }

    #[test]
    fn v1_request_and_reply_with_not_found() {
        let mut out = Vec::new();
        SetupOutputs {
            frequency: None,
            names: vec!["timestamp".into()],
        }
        .encode(&mut out)
        .unwrap();
        assert_eq!(out, b"\x00\x0cOtimestamp");
        out.clear();
        let reply = SetupOutputsReply {
            recipe_id: Some(1),
            types: vec![FieldStatus::Type(RtdeType::Double), FieldStatus::NotFound],
        };
        reply.encode(&mut out).unwrap();
        assert_eq!(out, b"\x00\x14O\x01DOUBLE,NOT_FOUND");
        assert_eq!(
            SetupOutputsReply::decode(&out[3..], ProtocolVersion::V2).unwrap(),
            reply
        );
        let v1 = SetupOutputsReply::decode(b"DOUBLE,VECTOR6D", ProtocolVersion::V1).unwrap();
        assert_eq!(v1.recipe_id, None);
        assert_eq!(v1.types.len(), 2);
    }
}
