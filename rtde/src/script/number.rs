//! Validating values for URScript text: finite numbers, identifiers, string literals and
//! register numbers. Once built, they can only print text the controller reads as intended,
//! so no script can be injected through a number or a message.

use crate::error::{Error, Result};

/// A finite number, printed in plain decimal (never `NaN`, `inf` or an exponent).
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
pub struct Num(f64);

impl Num {
    /// Validates `v`; `what` names the parameter in the error.
    pub fn new(v: f64, what: &str) -> Result<Self> {
        if v.is_finite() {
            Ok(Num(if v == 0.0 { 0.0 } else { v }))
        } else {
            Err(Error::NotFinite {
                what: what.to_string(),
                value: v,
            })
        }
    }

    /// The value.
    pub fn get(self) -> f64 {
        self.0
    }
}

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Rust's shortest round-trip form, without exponent; integers get ".0" so the
        // controller parses a float.
        let s = format!("{}", self.0);
        if s.contains('.') {
            f.write_str(&s)
        } else {
            write!(f, "{s}.0")
        }
    }
}

/// A URScript identifier (program or variable name): `^[A-Za-z_][A-Za-z0-9_]*$`, at most 31
/// characters (URCL `prepareScript`), not a keyword.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Ident(String);

const KEYWORDS: &[&str] = &[
    "def", "sec", "end", "if", "elif", "else", "while", "for", "return", "thread", "run", "kill",
    "global", "local", "True", "False", "and", "or", "not", "xor", "halt", "break", "continue",
];

impl Ident {
    /// Validates a name.
    pub fn new(name: &str) -> Result<Self> {
        let bad = |detail: String| Error::Script {
            what: "identifier",
            detail,
        };
        let mut chars = name.chars();
        match chars.next() {
            Some(c) if c.is_ascii_alphabetic() || c == '_' => {}
            _ => return Err(bad(format!("{name:?} must start with a letter or '_'"))),
        }
        if !chars.all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(bad(format!(
                "{name:?} may hold only letters, digits and '_'"
            )));
        }
        if name.len() > 31 {
            return Err(bad(format!("{name:?} is longer than 31 characters")));
        }
        if KEYWORDS.contains(&name) {
            return Err(bad(format!("{name:?} is a URScript keyword")));
        }
        Ok(Ident(name.to_string()))
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for Ident {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// A string literal: printable ASCII without `"` or `\`, so it can never end the literal.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Text(String);

impl Text {
    /// Validates a message (at most 255 bytes).
    pub fn new(s: &str) -> Result<Self> {
        if let Some(c) = s
            .chars()
            .find(|c| !(' '..='~').contains(c) || *c == '"' || *c == '\\')
        {
            return Err(Error::Script {
                what: "string literal",
                detail: format!("character {c:?} not allowed in {s:?}"),
            });
        }
        if s.len() > 255 {
            return Err(Error::Script {
                what: "string literal",
                detail: format!("{} bytes, at most 255", s.len()),
            });
        }
        Ok(Text(s.to_string()))
    }
}

impl std::fmt::Display for Text {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "\"{}\"", self.0)
    }
}

/// The first general-purpose register of the external-client range. Registers 0–23 belong to
/// fieldbuses (EtherNet/IP, PROFINET, MODBUS reserve them).
pub const EXTERNAL_REGISTER_MIN: u8 = 24;
/// The last general-purpose int/double register.
pub const REGISTER_MAX: u8 = 47;

/// A general-purpose int/double register number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Register(u8);

impl Register {
    /// A register of the external-client range 24–47 (the default).
    pub fn new(n: u8) -> Result<Self> {
        if (EXTERNAL_REGISTER_MIN..=REGISTER_MAX).contains(&n) {
            Ok(Register(n))
        } else {
            Err(Error::Script {
                what: "register",
                detail: format!(
                    "{n} outside the external-client range {EXTERNAL_REGISTER_MIN}-{REGISTER_MAX} (0-23 belong to fieldbuses)"
                ),
            })
        }
    }

    /// Any register 0–47, including the fieldbus range: only for cells without fieldbus.
    pub fn new_including_fieldbus(n: u8) -> Result<Self> {
        if n <= REGISTER_MAX {
            Ok(Register(n))
        } else {
            Err(Error::Script {
                what: "register",
                detail: format!("{n} above {REGISTER_MAX}"),
            })
        }
    }

    /// The number.
    pub fn get(self) -> u8 {
        self.0
    }

    /// The RTDE input field that feeds `read_input_integer_register(n)`.
    pub fn input_int_field(self) -> String {
        format!("input_int_register_{}", self.0)
    }

    /// The RTDE input field that feeds `read_input_float_register(n)`.
    pub fn input_double_field(self) -> String {
        format!("input_double_register_{}", self.0)
    }

    /// The RTDE output field written by `write_output_integer_register(n, _)`.
    pub fn output_int_field(self) -> String {
        format!("output_int_register_{}", self.0)
    }

    /// The RTDE output field written by `write_output_float_register(n, _)`.
    pub fn output_double_field(self) -> String {
        format!("output_double_register_{}", self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_print_plain_and_refuse_non_finite() {
        assert_eq!(Num::new(1.0, "a").unwrap().to_string(), "1.0");
        assert_eq!(Num::new(-0.0, "a").unwrap().to_string(), "0.0");
        assert_eq!(Num::new(0.1, "a").unwrap().to_string(), "0.1");
        assert_eq!(Num::new(1e-7, "a").unwrap().to_string(), "0.0000001");
        assert_eq!(Num::new(-2.5e3, "a").unwrap().to_string(), "-2500.0");
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let e = Num::new(bad, "movej q[2]").unwrap_err();
            assert!(e.to_string().contains("movej q[2]"), "{e}");
        }
    }

    #[test]
    fn identifiers_texts_registers() {
        assert!(Ident::new("hp_step_12").is_ok());
        for bad in ["", "1abc", "a b", "x\nend", "def", &"a".repeat(32), "a-b"] {
            assert!(Ident::new(bad).is_err(), "{bad:?}");
        }
        assert_eq!(
            Text::new("reach done").unwrap().to_string(),
            "\"reach done\""
        );
        for bad in ["a\"b", "a\\b", "line\nbreak", "é"] {
            assert!(Text::new(bad).is_err(), "{bad:?}");
        }
        assert!(Register::new(24).is_ok() && Register::new(47).is_ok());
        assert!(Register::new(23).is_err() && Register::new(48).is_err());
        assert!(Register::new_including_fieldbus(0).is_ok());
        assert_eq!(
            Register::new(30).unwrap().input_int_field(),
            "input_int_register_30"
        );
    }
}
