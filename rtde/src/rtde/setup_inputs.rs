//! `'I'` CONTROL_PACKAGE_SETUP_INPUTS: fields the client will write.
//!
//! # Format
//! ```text
//! request: names (comma-separated; no frequency in any version)
//! reply:   u8 input_recipe_id | types (NOT_FOUND / IN_USE possible)
//! ```
//! Recipe ids count from 1 per connection, in setup order (ur_rtde hardcodes 1..23).

use super::header::{write_package, PackageType};
use super::recipe::{join_names, split_names};
use super::setup_outputs::{parse_types, write_types};
use super::types::FieldStatus;
use crate::error::Result;
use crate::wire::Reader;

/// Client → controller: the input recipe.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SetupInputs {
    /// Field names in order.
    pub names: Vec<String>,
}

impl SetupInputs {
    /// Appends the whole package.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        write_package(out, PackageType::SetupInputs as u8, |o| {
            o.extend_from_slice(join_names(&self.names).as_bytes());
            Ok(())
        })
    }

    /// Parses the payload; empty names are dropped.
    pub fn decode(payload: &[u8]) -> Result<Self> {
        Ok(Self {
            names: split_names(payload),
        })
    }
}

/// Controller → client: the recipe id and one type (or NOT_FOUND / IN_USE) per name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SetupInputsReply {
    /// The input recipe id (0 when the setup failed).
    pub recipe_id: u8,
    /// One entry per requested name, in order.
    pub types: Vec<FieldStatus>,
}

impl SetupInputsReply {
    /// Appends the whole package.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        write_package(out, PackageType::SetupInputs as u8, |o| {
            o.push(self.recipe_id);
            write_types(&self.types, o);
            Ok(())
        })
    }

    /// Parses the payload.
    pub fn decode(payload: &[u8]) -> Result<Self> {
        let mut r = Reader::new(payload);
        let recipe_id = r.u8("CONTROL_PACKAGE_SETUP_INPUTS recipe id")?;
        Ok(Self {
            recipe_id,
            types: parse_types(r.rest())?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rtde::types::RtdeType;

    #[test]
    fn golden_bytes_with_in_use() {
        let mut out = Vec::new();
        SetupInputs {
            names: vec![
                "input_int_register_24".into(),
                "speed_slider_fraction".into(),
            ],
        }
        .encode(&mut out)
        .unwrap();
        assert_eq!(out, b"\x00\x2eIinput_int_register_24,speed_slider_fraction");
        assert_eq!(
            SetupInputs::decode(b"input_int_register_0,external_force_torque,")
                .unwrap()
                .names,
            vec!["input_int_register_0", "external_force_torque"]
        );
        out.clear();
        let reply = SetupInputsReply {
            recipe_id: 3,
            types: vec![FieldStatus::InUse, FieldStatus::Type(RtdeType::Double)],
        };
        reply.encode(&mut out).unwrap();
        assert_eq!(out, b"\x00\x11I\x03IN_USE,DOUBLE");
        assert_eq!(SetupInputsReply::decode(&out[3..]).unwrap(), reply);
    }
}
