//! Recipes: an ordered list of (field name, type), typed once, then used for every package.
//!
//! Decoding a data package into a caller's `&mut [Value]` walks the types and writes fixed-size
//! values: no allocation. Encoding (the mock's output stream, a client's inputs) checks each
//! value's type against the recipe.

use super::field_table::FIELDS;
use super::types::{FieldStatus, RtdeType, Value};
use crate::error::{Error, Result};

/// The name list of a setup request may be at most this long (UR manual, RTDE page).
pub const MAX_NAME_LIST_BYTES: usize = 2048;

/// The type of a standard RTDE field, from the field table.
pub fn field_type(name: &str) -> Option<RtdeType> {
    FIELDS
        .binary_search_by(|(n, _)| (*n).cmp(name))
        .ok()
        .map(|i| FIELDS[i].1)
}

/// One field of a recipe.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecipeField {
    /// The RTDE field name (case-sensitive).
    pub name: String,
    /// Its type.
    pub ty: RtdeType,
}

/// An ordered list of typed fields: the layout of one kind of data package.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Recipe {
    fields: Vec<RecipeField>,
    payload_len: usize,
}

impl Recipe {
    /// A recipe of standard field names, typed by the field table. Unknown names are an error.
    pub fn from_names<S: AsRef<str>>(names: &[S]) -> Result<Self> {
        let fields = names
            .iter()
            .map(|n| {
                let name = n.as_ref();
                field_type(name)
                    .map(|ty| RecipeField {
                        name: name.to_string(),
                        ty,
                    })
                    .ok_or_else(|| Error::UnknownField {
                        name: name.to_string(),
                    })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self::from_fields(fields))
    }

    /// A recipe from the types the controller returned for the requested names.
    ///
    /// The server's types win over the table (a client must parse with what the controller
    /// says). `NOT_FOUND`/`IN_USE` entries are errors naming every such field.
    pub fn from_reply<S: AsRef<str>>(names: &[S], types: &[FieldStatus]) -> Result<Self> {
        if names.len() != types.len() {
            return Err(Error::ValueCount {
                required: names.len(),
                actual: types.len(),
            });
        }
        let pick = |want: FieldStatus| -> Vec<String> {
            names
                .iter()
                .zip(types)
                .filter(|(_, t)| **t == want)
                .map(|(n, _)| n.as_ref().to_string())
                .collect()
        };
        let not_found = pick(FieldStatus::NotFound);
        if !not_found.is_empty() {
            return Err(Error::NotFound { fields: not_found });
        }
        let in_use = pick(FieldStatus::InUse);
        if !in_use.is_empty() {
            return Err(Error::InUse { fields: in_use });
        }
        let fields = names
            .iter()
            .zip(types)
            .filter_map(|(n, t)| match t {
                FieldStatus::Type(ty) => Some(RecipeField {
                    name: n.as_ref().to_string(),
                    ty: *ty,
                }),
                _ => None,
            })
            .collect();
        Ok(Self::from_fields(fields))
    }

    /// A recipe from explicit fields.
    pub fn from_fields(fields: Vec<RecipeField>) -> Self {
        let payload_len = fields.iter().map(|f| f.ty.size()).sum();
        Recipe {
            fields,
            payload_len,
        }
    }

    /// The fields in order.
    pub fn fields(&self) -> &[RecipeField] {
        &self.fields
    }

    /// The field names in order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.fields.iter().map(|f| f.name.as_str())
    }

    /// Number of fields.
    pub fn len(&self) -> usize {
        self.fields.len()
    }

    /// True when the recipe has no fields.
    pub fn is_empty(&self) -> bool {
        self.fields.is_empty()
    }

    /// Position of a field by name.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.fields.iter().position(|f| f.name == name)
    }

    /// Bytes of the values of one data package (without the recipe id).
    pub fn payload_len(&self) -> usize {
        self.payload_len
    }

    /// One zero value per field, a buffer to decode into.
    pub fn zero_values(&self) -> Vec<Value> {
        self.fields.iter().map(|f| f.ty.zero()).collect()
    }

    /// Decodes the values of one data package into `out` (one slot per field). No allocation.
    ///
    /// `values` is the package payload after the recipe id; its length must match exactly.
    pub fn decode_into(&self, values: &[u8], out: &mut [Value]) -> Result<()> {
        if values.len() != self.payload_len {
            return Err(Error::RecipeSize {
                recipe_id: None,
                required: self.payload_len,
                actual: values.len(),
            });
        }
        if out.len() != self.fields.len() {
            return Err(Error::ValueCount {
                required: self.fields.len(),
                actual: out.len(),
            });
        }
        // The total length is checked above, so every field's slice is in bounds.
        let mut pos = 0;
        for (f, slot) in self.fields.iter().zip(out.iter_mut()) {
            let n = f.ty.size();
            *slot = f.ty.decode_exact(&values[pos..pos + n]);
            pos += n;
        }
        Ok(())
    }

    /// Decodes the values of one data package field by field into a caller's own struct:
    /// `f(index, field, value)` is called once per field, in order. No allocation.
    ///
    /// ```
    /// use hp_rtde::rtde::{Recipe, Value};
    /// struct State { t: f64, q: [f64; 6] }
    /// let recipe = Recipe::from_names(&["timestamp", "actual_q"]).unwrap();
    /// let mut bytes = Vec::new();
    /// recipe.encode_values(&[Value::Double(40.0), Value::Vector6d([0.5; 6])], &mut bytes).unwrap();
    /// let mut s = State { t: 0.0, q: [0.0; 6] };
    /// recipe.decode_each(&bytes, |i, _, v| match (i, v) {
    ///     (0, Value::Double(t)) => s.t = t,
    ///     (1, Value::Vector6d(q)) => s.q = q,
    ///     _ => {}
    /// }).unwrap();
    /// assert_eq!((s.t, s.q[5]), (40.0, 0.5));
    /// ```
    pub fn decode_each(
        &self,
        values: &[u8],
        mut f: impl FnMut(usize, &RecipeField, Value),
    ) -> Result<()> {
        if values.len() != self.payload_len {
            return Err(Error::RecipeSize {
                recipe_id: None,
                required: self.payload_len,
                actual: values.len(),
            });
        }
        let mut pos = 0;
        for (i, field) in self.fields.iter().enumerate() {
            let n = field.ty.size();
            f(i, field, field.ty.decode_exact(&values[pos..pos + n]));
            pos += n;
        }
        Ok(())
    }

    /// Appends the wire bytes of `values` (one per field, types must match).
    pub fn encode_values(&self, values: &[Value], out: &mut Vec<u8>) -> Result<()> {
        if values.len() != self.fields.len() {
            return Err(Error::ValueCount {
                required: self.fields.len(),
                actual: values.len(),
            });
        }
        for (f, v) in self.fields.iter().zip(values) {
            if v.rtde_type() != f.ty {
                return Err(Error::TypeMismatch {
                    field: f.name.clone(),
                    expected: f.ty.as_str(),
                    actual: v.rtde_type().as_str(),
                });
            }
        }
        out.reserve(self.payload_len);
        values.iter().for_each(|v| v.write(out));
        Ok(())
    }
}

/// The comma-separated name list of a setup request (no trailing comma).
pub fn join_names<S: AsRef<str>>(names: &[S]) -> String {
    let mut s = String::new();
    for (i, n) in names.iter().enumerate() {
        if i > 0 {
            s.push(',');
        }
        s.push_str(n.as_ref());
    }
    s
}

/// Splits a comma-separated list, ignoring empty entries (ur_rtde ends lists with a comma).
pub fn split_names(bytes: &[u8]) -> Vec<String> {
    bytes
        .split(|b| *b == b',')
        .filter(|s| !s.is_empty())
        .map(crate::wire::text)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn field_table_matches_json() {
        let json: serde_json::Map<String, serde_json::Value> = serde_json::from_str(
            &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/rtde_fields.json"))
                .unwrap(),
        )
        .unwrap();
        assert_eq!(json.len(), FIELDS.len());
        assert_eq!(FIELDS.len(), 419);
        for (name, ty) in &json {
            assert_eq!(
                field_type(name).map(RtdeType::as_str),
                ty.as_str(),
                "{name}"
            );
        }
        assert!(FIELDS.windows(2).all(|w| w[0].0 < w[1].0), "table sorted");
    }

    #[test]
    fn decode_and_encode_values() {
        let r = Recipe::from_names(&["timestamp", "actual_q", "robot_mode", "joint_mode"]).unwrap();
        assert_eq!(r.payload_len(), 8 + 48 + 4 + 24);
        let values = [
            Value::Double(42.5),
            Value::Vector6d([0.1, -0.2, 0.3, -0.4, 0.5, -0.6]),
            Value::Int32(7),
            Value::Vector6Int32([253; 6]),
        ];
        let mut bytes = Vec::new();
        r.encode_values(&values, &mut bytes).unwrap();
        assert_eq!(&bytes[..8], &42.5f64.to_be_bytes());
        let mut out = r.zero_values();
        r.decode_into(&bytes, &mut out).unwrap();
        assert_eq!(out, values);
        assert!(matches!(
            r.decode_into(&bytes[1..], &mut out),
            Err(Error::RecipeSize {
                required: 84,
                actual: 83,
                ..
            })
        ));
        let mut wrong = values;
        wrong[2] = Value::Double(7.0);
        assert!(matches!(
            r.encode_values(&wrong, &mut bytes),
            Err(Error::TypeMismatch { field, .. }) if field == "robot_mode"
        ));
    }

    #[test]
    fn unknown_name_and_not_found_are_named() {
        assert!(matches!(
            Recipe::from_names(&["timestamp", "actual_Q"]),
            Err(Error::UnknownField { name }) if name == "actual_Q"
        ));
        let err = Recipe::from_reply(
            &["timestamp", "payload_inertia", "tool_temperature"],
            &[
                FieldStatus::Type(RtdeType::Double),
                FieldStatus::NotFound,
                FieldStatus::NotFound,
            ],
        )
        .unwrap_err();
        assert_eq!(
            err.to_string(),
            "controller does not know the field(s) payload_inertia, tool_temperature"
        );
    }

    #[test]
    fn name_lists() {
        assert_eq!(join_names(&["a", "b"]), "a,b");
        assert_eq!(
            split_names(b"timestamp,actual_q,"),
            vec!["timestamp", "actual_q"]
        );
        assert!(split_names(b"").is_empty());
    }
}
