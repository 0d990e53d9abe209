//! `'U'` DATA_PACKAGE: the values of one recipe.
//!
//! # Format
//! ```text
//! inputs (client → controller), any version:  u8 recipe_id | values
//! outputs (controller → client), v2:          u8 recipe_id | values
//! outputs (controller → client), v1:          values (no recipe id)
//! ```
//! The values are only meaningful with the recipe; [`DataPackage::values`] keeps them raw and
//! [`Recipe::decode_into`] types them without allocating.

use super::header::{write_package, PackageType};
use super::recipe::Recipe;
use super::types::Value;
use crate::error::{Error, Result};

/// A data package with its raw value bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DataPackage {
    /// The recipe id; `None` only for v1 outputs.
    pub recipe_id: Option<u8>,
    /// The value bytes, in recipe order.
    pub values: Vec<u8>,
}

impl DataPackage {
    /// Appends the whole package.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<()> {
        write_package(out, PackageType::DataPackage as u8, |o| {
            if let Some(id) = self.recipe_id {
                o.push(id);
            }
            o.extend_from_slice(&self.values);
            Ok(())
        })
    }

    /// Parses the payload; `has_recipe_id` is false only for v1 outputs.
    pub fn decode(payload: &[u8], has_recipe_id: bool) -> Result<Self> {
        let (recipe_id, values) = split_data(payload, has_recipe_id)?;
        Ok(Self {
            recipe_id,
            values: values.to_vec(),
        })
    }

    /// Types the values with `recipe` into `out`, without allocating.
    pub fn decode_values(&self, recipe: &Recipe, out: &mut [Value]) -> Result<()> {
        decode_values(self.recipe_id, &self.values, recipe, out)
    }
}

/// Splits a data payload into recipe id and value bytes, borrowing (the allocation-free path).
pub fn split_data(payload: &[u8], has_recipe_id: bool) -> Result<(Option<u8>, &[u8])> {
    if !has_recipe_id {
        return Ok((None, payload));
    }
    match payload.split_first() {
        Some((id, rest)) => Ok((Some(*id), rest)),
        None => Err(Error::Truncated {
            what: "DATA_PACKAGE recipe id",
            needed: 1,
            available: 0,
        }),
    }
}

/// Types borrowed value bytes with `recipe`; a size mismatch names the recipe id.
pub fn decode_values(
    recipe_id: Option<u8>,
    values: &[u8],
    recipe: &Recipe,
    out: &mut [Value],
) -> Result<()> {
    recipe.decode_into(values, out).map_err(|e| match e {
        Error::RecipeSize {
            required, actual, ..
        } => Error::RecipeSize {
            recipe_id,
            required,
            actual,
        },
        e => e,
    })
}

/// Appends a whole data package built from typed values: what the mock streams and what a
/// client sends as inputs, without an intermediate buffer.
pub fn encode_data(
    recipe_id: Option<u8>,
    recipe: &Recipe,
    values: &[Value],
    out: &mut Vec<u8>,
) -> Result<()> {
    write_package(out, PackageType::DataPackage as u8, |o| {
        if let Some(id) = recipe_id {
            o.push(id);
        }
        recipe.encode_values(values, o)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn golden_bytes_input_package() {
        let recipe =
            Recipe::from_names(&["input_int_register_24", "input_double_register_24"]).unwrap();
        let mut out = Vec::new();
        encode_data(
            Some(1),
            &recipe,
            &[Value::Int32(-2), Value::Double(1.5)],
            &mut out,
        )
        .unwrap();
        assert_eq!(
            out,
            [0, 16, b'U', 1, 0xFF, 0xFF, 0xFF, 0xFE, 0x3F, 0xF8, 0, 0, 0, 0, 0, 0]
        );
        let pkg = DataPackage::decode(&out[3..], true).unwrap();
        assert_eq!(pkg.recipe_id, Some(1));
        let mut vals = recipe.zero_values();
        pkg.decode_values(&recipe, &mut vals).unwrap();
        assert_eq!(vals, [Value::Int32(-2), Value::Double(1.5)]);
        let v1 = DataPackage::decode(&out[4..], false).unwrap();
        assert_eq!(v1.recipe_id, None);
        assert!(matches!(
            decode_values(Some(9), &out[5..], &recipe, &mut vals),
            Err(Error::RecipeSize {
                recipe_id: Some(9),
                required: 12,
                actual: 11
            })
        ));
        assert!(matches!(
            DataPackage::decode(&[], true),
            Err(Error::Truncated { .. })
        ));
    }
}
