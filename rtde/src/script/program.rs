//! URScript programs: typed instructions, framed as the controller wants them.
//!
//! # Format
//! ```text
//! def hp_step():            <- `def` or `sec` and the name in column 0
//!   movej([0.0, ...], a=1.4, v=1.05)
//!   sync()                  <- every body line indented
//! end                       <- `end` in column 0, then a newline
//! ```
//! A new program replaces the running one; `sec` programs run beside it without start/stop
//! feedback.

use super::number::{Ident, Num, Register, Text};
use crate::error::{Error, Result};

/// Joint positions (rad), every one finite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointTarget([Num; 6]);

impl JointTarget {
    /// Validates six joint angles (rad).
    pub fn new(q: [f64; 6]) -> Result<Self> {
        let mut out = [Num::new(0.0, "")?; 6];
        for (i, (o, v)) in out.iter_mut().zip(q).enumerate() {
            *o = Num::new(v, &format!("joint target q[{i}]"))?;
        }
        Ok(JointTarget(out))
    }

    /// The angles (rad).
    pub fn get(&self) -> [f64; 6] {
        std::array::from_fn(|i| self.0[i].get())
    }
}

fn list(v: &[Num]) -> String {
    let items: Vec<String> = v.iter().map(|n| n.to_string()).collect();
    items.join(", ")
}

/// `movej(q, a, v, t, r)`: move in joint space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveJ {
    q: JointTarget,
    a: Num,
    v: Num,
    t: Option<Num>,
    r: Option<Num>,
}

impl MoveJ {
    /// URScript's default joint acceleration (rad/s²).
    pub const DEFAULT_A: f64 = 1.4;
    /// URScript's default joint speed (rad/s).
    pub const DEFAULT_V: f64 = 1.05;

    /// A move to `q` (rad) with the default acceleration and speed.
    pub fn new(q: [f64; 6]) -> Result<Self> {
        Ok(Self {
            q: JointTarget::new(q)?,
            a: Num::new(Self::DEFAULT_A, "movej a")?,
            v: Num::new(Self::DEFAULT_V, "movej v")?,
            t: None,
            r: None,
        })
    }

    /// Joint acceleration (rad/s², > 0).
    pub fn a(mut self, a: f64) -> Result<Self> {
        self.a = positive(a, "movej a")?;
        Ok(self)
    }

    /// Joint speed (rad/s, > 0).
    pub fn v(mut self, v: f64) -> Result<Self> {
        self.v = positive(v, "movej v")?;
        Ok(self)
    }

    /// Duration (s, ≥ 0); when > 0 the controller ignores a and v.
    pub fn t(mut self, t: f64) -> Result<Self> {
        self.t = Some(non_negative(t, "movej t")?);
        Ok(self)
    }

    /// Blend radius (m, ≥ 0).
    pub fn r(mut self, r: f64) -> Result<Self> {
        self.r = Some(non_negative(r, "movej r")?);
        Ok(self)
    }

    /// The target.
    pub fn target(&self) -> JointTarget {
        self.q
    }
}

fn positive(v: f64, what: &str) -> Result<Num> {
    let n = Num::new(v, what)?;
    if v > 0.0 {
        Ok(n)
    } else {
        Err(Error::Script {
            what: "argument",
            detail: format!("{what} = {v} must be > 0"),
        })
    }
}

fn non_negative(v: f64, what: &str) -> Result<Num> {
    let n = Num::new(v, what)?;
    if v >= 0.0 {
        Ok(n)
    } else {
        Err(Error::Script {
            what: "argument",
            detail: format!("{what} = {v} must be >= 0"),
        })
    }
}

/// One URScript statement hpreach writes.
#[derive(Debug, Clone, PartialEq)]
pub enum Instruction {
    /// `movej(...)`.
    MoveJ(MoveJ),
    /// `stopj(a)`: decelerate to zero (rad/s²).
    StopJ(Num),
    /// `sleep(t)` (s).
    Sleep(Num),
    /// `sync()`: wait one control cycle.
    Sync,
    /// `textmsg("...")`: shows in the log and as a primary-interface TEXT/KEY message.
    TextMsg(Text),
    /// `set_tcp(p[x, y, z, rx, ry, rz])` (m, rad).
    SetTcp([Num; 6]),
    /// `name = read_input_integer_register(n)`.
    ReadInputIntegerRegister(Ident, Register),
    /// `name = read_input_float_register(n)`.
    ReadInputFloatRegister(Ident, Register),
    /// `write_output_integer_register(n, value)`.
    WriteOutputIntegerRegister(Register, i32),
    /// `write_output_float_register(n, value)`.
    WriteOutputFloatRegister(Register, Num),
}

impl Instruction {
    /// The statement text (no indentation, no newline).
    pub fn to_text(&self) -> String {
        match self {
            Self::MoveJ(m) => {
                let mut s = format!("movej([{}], a={}, v={}", list(&m.q.0), m.a, m.v);
                if let Some(t) = m.t {
                    s.push_str(&format!(", t={t}"));
                }
                if let Some(r) = m.r {
                    s.push_str(&format!(", r={r}"));
                }
                s.push(')');
                s
            }
            Self::StopJ(a) => format!("stopj({a})"),
            Self::Sleep(t) => format!("sleep({t})"),
            Self::Sync => "sync()".into(),
            Self::TextMsg(t) => format!("textmsg({t})"),
            Self::SetTcp(p) => format!("set_tcp(p[{}])", list(p)),
            Self::ReadInputIntegerRegister(v, r) => {
                format!("{v} = read_input_integer_register({})", r.get())
            }
            Self::ReadInputFloatRegister(v, r) => {
                format!("{v} = read_input_float_register({})", r.get())
            }
            Self::WriteOutputIntegerRegister(r, v) => {
                format!("write_output_integer_register({}, {v})", r.get())
            }
            Self::WriteOutputFloatRegister(r, v) => {
                format!("write_output_float_register({}, {v})", r.get())
            }
        }
    }
}

/// `def` (a program, replaces the running one, reports start/stop) or `sec` (secondary).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProgramKind {
    /// `def name():`.
    Def,
    /// `sec name():`.
    Sec,
}

/// A URScript program built from typed instructions.
#[derive(Debug, Clone, PartialEq)]
pub struct Program {
    kind: ProgramKind,
    name: Ident,
    body: Vec<Instruction>,
}

impl Program {
    /// An empty `def name():` program.
    pub fn def(name: &str) -> Result<Self> {
        Ok(Self {
            kind: ProgramKind::Def,
            name: Ident::new(name)?,
            body: Vec::new(),
        })
    }

    /// An empty `sec name():` program.
    pub fn sec(name: &str) -> Result<Self> {
        Ok(Self {
            kind: ProgramKind::Sec,
            ..Self::def(name)?
        })
    }

    /// The program name (what KEY PROGRAM_XXX_STARTED reports).
    pub fn name(&self) -> &str {
        self.name.as_str()
    }

    /// The instructions.
    pub fn body(&self) -> &[Instruction] {
        &self.body
    }

    /// Appends an instruction.
    pub fn push(&mut self, i: Instruction) -> &mut Self {
        self.body.push(i);
        self
    }

    /// `movej`.
    pub fn movej(&mut self, m: MoveJ) -> &mut Self {
        self.push(Instruction::MoveJ(m))
    }

    /// `stopj(a)`, a in rad/s² (> 0).
    pub fn stopj(&mut self, a: f64) -> Result<&mut Self> {
        Ok(self.push(Instruction::StopJ(positive(a, "stopj a")?)))
    }

    /// `sleep(t)`, t in s (≥ 0).
    pub fn sleep(&mut self, t: f64) -> Result<&mut Self> {
        Ok(self.push(Instruction::Sleep(non_negative(t, "sleep t")?)))
    }

    /// `sync()`.
    pub fn sync(&mut self) -> &mut Self {
        self.push(Instruction::Sync)
    }

    /// `textmsg("...")`.
    pub fn textmsg(&mut self, s: &str) -> Result<&mut Self> {
        Ok(self.push(Instruction::TextMsg(Text::new(s)?)))
    }

    /// `set_tcp(p[...])`: x, y, z in m, rotation vector in rad.
    pub fn set_tcp(&mut self, pose: [f64; 6]) -> Result<&mut Self> {
        let mut p = [Num::new(0.0, "")?; 6];
        for (i, (o, v)) in p.iter_mut().zip(pose).enumerate() {
            *o = Num::new(v, &format!("set_tcp p[{i}]"))?;
        }
        Ok(self.push(Instruction::SetTcp(p)))
    }

    /// `var = read_input_integer_register(n)`.
    pub fn read_input_integer_register(&mut self, var: &str, r: Register) -> Result<&mut Self> {
        Ok(self.push(Instruction::ReadInputIntegerRegister(Ident::new(var)?, r)))
    }

    /// `var = read_input_float_register(n)`.
    pub fn read_input_float_register(&mut self, var: &str, r: Register) -> Result<&mut Self> {
        Ok(self.push(Instruction::ReadInputFloatRegister(Ident::new(var)?, r)))
    }

    /// `write_output_integer_register(n, v)`.
    pub fn write_output_integer_register(&mut self, r: Register, v: i32) -> &mut Self {
        self.push(Instruction::WriteOutputIntegerRegister(r, v))
    }

    /// `write_output_float_register(n, v)`.
    pub fn write_output_float_register(&mut self, r: Register, v: f64) -> Result<&mut Self> {
        let n = Num::new(v, &format!("write_output_float_register({})", r.get()))?;
        Ok(self.push(Instruction::WriteOutputFloatRegister(r, n)))
    }

    /// The program text: header in column 0, body indented by two spaces, `end`, newline.
    pub fn to_script(&self) -> String {
        let kw = match self.kind {
            ProgramKind::Def => "def",
            ProgramKind::Sec => "sec",
        };
        let mut s = format!("{kw} {}():\n", self.name);
        for i in &self.body {
            s.push_str("  ");
            s.push_str(&i.to_text());
            s.push('\n');
        }
        s.push_str("end\n");
        s
    }
}

/// A program text checked for the framing the controller needs, ready to send.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScriptText {
    /// `def` or `sec`.
    pub kind: ProgramKind,
    /// The program name.
    pub name: String,
    /// The text, ending in a newline.
    pub text: String,
}

impl From<&Program> for ScriptText {
    /// A typed program's text, ready to send: it is framed right by construction, so there
    /// is nothing for [`ScriptText::parse`] to check.
    fn from(program: &Program) -> Self {
        ScriptText {
            kind: program.kind,
            name: program.name().to_string(),
            text: program.to_script(),
        }
    }
}

impl ScriptText {
    /// Checks a hand-written program (e.g. from a file): first non-blank line `def name():` or
    /// `sec name():` in column 0, every other line but the last indented, the last non-blank
    /// line `end` in column 0; adds the final newline if missing. Only ASCII is accepted.
    pub fn parse(text: &str) -> Result<Self> {
        let bad = |detail: String| Error::Script {
            what: "program",
            detail,
        };
        if let Some((i, c)) = text.char_indices().find(|(_, c)| {
            !(c.is_ascii_graphic() || *c == ' ' || *c == '\n' || *c == '\t' || *c == '\r')
        }) {
            return Err(bad(format!(
                "character {c:?} at byte {i} is not plain ASCII"
            )));
        }
        let lines: Vec<(usize, &str)> = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .collect();
        let (first_no, first) = *lines.first().ok_or_else(|| bad("empty program".into()))?;
        let (kind, rest) = if let Some(r) = first.strip_prefix("def ") {
            (ProgramKind::Def, r)
        } else if let Some(r) = first.strip_prefix("sec ") {
            (ProgramKind::Sec, r)
        } else {
            return Err(bad(format!(
                "line {}: a program starts with 'def name():' or 'sec name():' in column 0",
                first_no + 1
            )));
        };
        let name = rest
            .trim_end()
            .strip_suffix("():")
            .ok_or_else(|| bad(format!("line {}: expected 'name():'", first_no + 1)))?;
        let name = Ident::new(name.trim())?.as_str().to_string();
        let (last_no, last) = *lines.last().ok_or_else(|| bad("empty program".into()))?;
        if lines.len() < 2 || last.trim_end() != "end" {
            return Err(bad(format!(
                "line {}: a program ends with 'end' in column 0",
                last_no + 1
            )));
        }
        for (no, l) in &lines[1..lines.len() - 1] {
            if !l.starts_with([' ', '\t']) {
                return Err(bad(format!("line {}: body lines must be indented", no + 1)));
            }
        }
        let mut text = text.replace("\r\n", "\n");
        if !text.ends_with('\n') {
            text.push('\n');
        }
        Ok(Self { kind, name, text })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn program_framing_and_instructions() {
        let mut p = Program::def("hp_step").unwrap();
        p.movej(
            MoveJ::new([0.0, -1.25, 1.0, -0.5, 0.25, 3.0])
                .unwrap()
                .a(1.2)
                .unwrap()
                .v(0.5)
                .unwrap(),
        );
        p.movej(
            MoveJ::new([0.0; 6])
                .unwrap()
                .t(2.0)
                .unwrap()
                .r(0.01)
                .unwrap(),
        );
        p.sync();
        p.sleep(0.5).unwrap();
        p.textmsg("step done").unwrap();
        p.stopj(2.0).unwrap();
        p.set_tcp([0.0, 0.0, 0.0848, 0.0, 0.0, 0.0]).unwrap();
        let r = Register::new(24).unwrap();
        p.read_input_integer_register("cmd", r).unwrap();
        p.read_input_float_register("x", r).unwrap();
        p.write_output_integer_register(r, -3);
        p.write_output_float_register(r, 0.125).unwrap();
        assert_eq!(
            p.to_script(),
            "def hp_step():\n\
             \x20 movej([0.0, -1.25, 1.0, -0.5, 0.25, 3.0], a=1.2, v=0.5)\n\
             \x20 movej([0.0, 0.0, 0.0, 0.0, 0.0, 0.0], a=1.4, v=1.05, t=2.0, r=0.01)\n\
             \x20 sync()\n\
             \x20 sleep(0.5)\n\
             \x20 textmsg(\"step done\")\n\
             \x20 stopj(2.0)\n\
             \x20 set_tcp(p[0.0, 0.0, 0.0848, 0.0, 0.0, 0.0])\n\
             \x20 cmd = read_input_integer_register(24)\n\
             \x20 x = read_input_float_register(24)\n\
             \x20 write_output_integer_register(24, -3)\n\
             \x20 write_output_float_register(24, 0.125)\n\
             end\n"
        );
        let checked = ScriptText::parse(&p.to_script()).unwrap();
        assert_eq!(
            (checked.kind, checked.name.as_str()),
            (ProgramKind::Def, "hp_step")
        );
        assert!(Program::sec("watch")
            .unwrap()
            .to_script()
            .starts_with("sec watch():\n"));
    }

    #[test]
    fn only_finite_and_sane_numbers_are_written() {
        let e = MoveJ::new([0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0]).unwrap_err();
        assert!(e.to_string().contains("q[1]"), "{e}");
        assert!(MoveJ::new([0.0; 6]).unwrap().a(f64::INFINITY).is_err());
        assert!(MoveJ::new([0.0; 6]).unwrap().v(0.0).is_err());
        assert!(MoveJ::new([0.0; 6]).unwrap().t(-1.0).is_err());
        let mut p = Program::def("p").unwrap();
        assert!(p.sleep(f64::NAN).is_err());
        assert!(p.textmsg("x\")\n  halt()\n").is_err());
        assert!(p
            .set_tcp([0.0, 0.0, f64::NEG_INFINITY, 0.0, 0.0, 0.0])
            .is_err());
        assert!(p
            .read_input_integer_register("a = 1", Register::new(30).unwrap())
            .is_err());
        assert!(p.body().is_empty());
        assert!(Program::def("x():\n  halt()\nend\ndef y").is_err());
    }

    #[test]
    fn a_program_converts_to_the_script_text_its_parse_gives() {
        let mut def = Program::def("hp_step").unwrap();
        def.movej(MoveJ::new([0.0, -1.25, 1.0, -0.5, 0.25, 3.0]).unwrap());
        def.textmsg("moved").unwrap();
        let mut sec = Program::sec("watch").unwrap();
        sec.sync();
        for p in [def, sec, Program::def("empty").unwrap()] {
            let direct = ScriptText::from(&p);
            assert_eq!(direct, ScriptText::parse(&p.to_script()).unwrap());
            assert_eq!(direct.name, p.name());
            assert!(direct.text.ends_with("end\n"));
        }
        assert_eq!(
            ScriptText::from(&Program::sec("watch").unwrap()).kind,
            ProgramKind::Sec
        );
    }

    #[test]
    fn script_text_checks_framing() {
        let ok = ScriptText::parse("def a():\n  textmsg(\"x\")\nend").unwrap();
        assert_eq!(ok.text, "def a():\n  textmsg(\"x\")\nend\n");
        for bad in [
            "",
            "  def a():\n  x()\nend\n",
            "def a():\nx()\nend\n",
            "def a():\n  x()\n",
            "def a:\n  x()\nend\n",
            "movej([0,0,0,0,0,0])\n",
            "def a():\n  textmsg(\"é\")\nend\n",
        ] {
            assert!(ScriptText::parse(bad).is_err(), "{bad:?}");
        }
    }
}
