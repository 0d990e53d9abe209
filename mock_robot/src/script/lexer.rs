//! URScript tokens: numbers, strings, names, keywords, operators and line ends, each with the
//! line and column (1-based) it starts at, so errors point where a controller would.

use super::{Pos, ScriptError};

/// One token.
#[derive(Debug, Clone, PartialEq)]
pub enum Tok {
    /// An integer literal.
    Int(i64),
    /// A floating-point literal.
    Float(f64),
    /// A string literal (quotes removed).
    Str(String),
    /// A name.
    Ident(String),
    /// A keyword (def, sec, end, if, elif, else, while, and, or, not, True, False, break,
    /// continue, halt, global, local, pass, return).
    Kw(&'static str),
    /// `p[`: the start of a pose literal.
    PoseOpen,
    /// Punctuation or an operator.
    Op(&'static str),
    /// End of a logical line.
    Newline,
    /// End of input.
    Eof,
}

/// A token and where it starts.
#[derive(Debug, Clone, PartialEq)]
pub struct Token {
    /// The token.
    pub tok: Tok,
    /// Its position.
    pub pos: Pos,
}

const KEYWORDS: [&str; 25] = [
    "def",
    "sec",
    "end",
    "if",
    "elif",
    "else",
    "while",
    "and",
    "or",
    "not",
    "True",
    "False",
    "break",
    "continue",
    "halt",
    "global",
    "local",
    "pass",
    "thread",
    "return",
    "run",
    "kill",
    "join",
    "enter_critical",
    "exit_critical",
];

const OPS2: [&str; 4] = ["==", "!=", "<=", ">="];
const OPS1: [&str; 14] = [
    "(", ")", "[", "]", ",", ":", "=", "<", ">", "+", "-", "*", "/", "%",
];

/// Splits `src` into tokens. Newlines inside brackets do not end a line; `#` starts a comment.
pub fn tokenize(src: &str) -> Result<Vec<Token>, ScriptError> {
    let chars: Vec<char> = src.chars().collect();
    let mut out = Vec::new();
    let (mut i, mut line, mut col) = (0usize, 1u32, 1u32);
    let mut depth = 0i32;
    while i < chars.len() {
        let c = chars[i];
        let pos = Pos { line, col };
        if c == '\n' {
            if depth == 0
                && !matches!(
                    out.last(),
                    Some(Token {
                        tok: Tok::Newline,
                        ..
                    }) | None
                )
            {
                out.push(Token {
                    tok: Tok::Newline,
                    pos,
                });
            }
            i += 1;
            line += 1;
            col = 1;
            continue;
        }
        if c == ' ' || c == '\t' || c == '\r' {
            i += 1;
            col += 1;
            continue;
        }
        if c == '#' {
            while i < chars.len() && chars[i] != '\n' {
                i += 1;
            }
            continue;
        }
        let start = i;
        let tok = if c.is_ascii_digit()
            || (c == '.' && chars.get(i + 1).is_some_and(|d| d.is_ascii_digit()))
        {
            let mut is_float = false;
            while i < chars.len() && chars[i].is_ascii_digit() {
                i += 1;
            }
            if i < chars.len() && chars[i] == '.' {
                is_float = true;
                i += 1;
                while i < chars.len() && chars[i].is_ascii_digit() {
                    i += 1;
                }
            }
            if i < chars.len() && (chars[i] == 'e' || chars[i] == 'E') {
                let mut j = i + 1;
                if j < chars.len() && (chars[j] == '+' || chars[j] == '-') {
                    j += 1;
                }
                if j < chars.len() && chars[j].is_ascii_digit() {
                    is_float = true;
                    i = j;
                    while i < chars.len() && chars[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let text: String = chars[start..i].iter().collect();
            if is_float {
                match text.parse::<f64>() {
                    Ok(v) => Tok::Float(v),
                    Err(_) => return Err(ScriptError::syntax(pos, format!("bad number {text}"))),
                }
            } else {
                match text.parse::<i64>() {
                    Ok(v) => Tok::Int(v),
                    Err(_) => return Err(ScriptError::syntax(pos, format!("bad number {text}"))),
                }
            }
        } else if c.is_alphabetic() || c == '_' {
            while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            let text: String = chars[start..i].iter().collect();
            if text == "p" && chars.get(i) == Some(&'[') {
                i += 1;
                depth += 1;
                Tok::PoseOpen
            } else if let Some(kw) = KEYWORDS.iter().find(|k| **k == text) {
                Tok::Kw(kw)
            } else {
                Tok::Ident(text)
            }
        } else if c == '"' || c == '\'' {
            i += 1;
            let mut s = String::new();
            loop {
                match chars.get(i) {
                    None | Some('\n') => {
                        return Err(ScriptError::syntax(pos, "unterminated string".into()))
                    }
                    Some(ch) if *ch == c => {
                        i += 1;
                        break;
                    }
                    Some(ch) => {
                        s.push(*ch);
                        i += 1;
                    }
                }
            }
            Tok::Str(s)
        } else {
            let two: String = chars[i..(i + 2).min(chars.len())].iter().collect();
            if let Some(op) = OPS2.iter().find(|o| **o == two) {
                i += 2;
                Tok::Op(op)
            } else if let Some(op) = OPS1.iter().find(|o| o.starts_with(c)) {
                i += 1;
                match *op {
                    "(" | "[" => depth += 1,
                    ")" | "]" => depth = (depth - 1).max(0),
                    _ => {}
                }
                Tok::Op(op)
            } else {
                return Err(ScriptError::syntax(
                    pos,
                    format!("unexpected character {c:?}"),
                ));
            }
        };
        col += (i - start) as u32;
        out.push(Token { tok, pos });
    }
    if !matches!(
        out.last(),
        Some(Token {
            tok: Tok::Newline,
            ..
        }) | None
    ) {
        out.push(Token {
            tok: Tok::Newline,
            pos: Pos { line, col },
        });
    }
    out.push(Token {
        tok: Tok::Eof,
        pos: Pos { line, col },
    });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn toks(src: &str) -> Vec<Tok> {
        tokenize(src).unwrap().into_iter().map(|t| t.tok).collect()
    }

    #[test]
    fn numbers_names_and_operators() {
        assert_eq!(
            toks("x = 1.5e2 + 3 # comment\n"),
            vec![
                Tok::Ident("x".into()),
                Tok::Op("="),
                Tok::Float(150.0),
                Tok::Op("+"),
                Tok::Int(3),
                Tok::Newline,
                Tok::Eof
            ]
        );
    }

    #[test]
    fn newlines_inside_brackets_are_joined_and_poses_recognised() {
        assert_eq!(
            toks("movej([1,\n 2], a=p[0])"),
            vec![
                Tok::Ident("movej".into()),
                Tok::Op("("),
                Tok::Op("["),
                Tok::Int(1),
                Tok::Op(","),
                Tok::Int(2),
                Tok::Op("]"),
                Tok::Op(","),
                Tok::Ident("a".into()),
                Tok::Op("="),
                Tok::PoseOpen,
                Tok::Int(0),
                Tok::Op("]"),
                Tok::Op(")"),
                Tok::Newline,
                Tok::Eof
            ]
        );
    }

    #[test]
    fn positions_are_one_based() {
        let t = tokenize("a\n  bb == 'x'").unwrap();
        assert_eq!(t[2].pos, Pos { line: 2, col: 3 });
        assert_eq!(t[3].pos, Pos { line: 2, col: 6 });
        assert_eq!(t[4].tok, Tok::Str("x".into()));
    }

    #[test]
    fn bad_input_is_an_error_not_a_panic() {
        assert!(tokenize("x = \"open").is_err());
        assert!(tokenize("x = $").is_err());
        assert!(tokenize("99999999999999999999999").is_err());
        assert!(tokenize("\u{0}\u{1}\u{ff}").is_err());
    }
}
