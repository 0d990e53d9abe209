//! URScript for the mock controller: a tokenizer, a parser and a stepped interpreter for a
//! documented subset, run by the controller clock.
//!
//! # The subset
//! - Programs: `def name():` / `sec name():` … `end`, or bare statements (run as one program).
//! - Functions (`def f(a, b=1):` … `return x` … `end`) and threads (`thread t():` … `end`),
//!   defined anywhere in the program; `h = run t()`, `join h`, `kill h`,
//!   `enter_critical` / `exit_critical`. Every thread runs one step per controller tick, the
//!   main thread first, each until it waits (a motion, `sleep`, `sync()`), so a section that
//!   does not wait is atomic. Variables at the program's top level are global; in a function
//!   or thread a plain assignment reaches an existing local, else an existing global, else
//!   makes a local (`global` / `local` say which).
//! - Statements: assignment (`x = e`, `global x = e`, `local x = e`, `q[i] = e`), `if` /
//!   `elif` / `else`, `while`, `break`, `continue`, `halt`, `pass`, `return`, calls.
//! - Values: int, float, bool, string, lists, poses `p[…]`; arithmetic `+ - * / %`,
//!   comparisons, `and` / `or` / `not`, indexing.
//! - Motion: `movej(q, a, v, t, r)` (joints or a pose), `movel(pose, a, v, t, r)` (a pose or
//!   joints), `speedj(qd, a, t)`, `servoj(q, a, v, t, lookahead_time, gain)`, `stopj(a)`,
//!   `stopl(a)`, `protective_stop()`; every motion ends on the joint grid.
//! - Kinematics and poses: `get_inverse_kin(x, qnear, …)`, `get_inverse_kin_has_solution`,
//!   `get_forward_kin(q, tcp)`, `pose_trans`, `pose_inv`, `pose_add`, `pose_sub`,
//!   `pose_dist`, `get_actual_tcp_pose()`, `get_target_tcp_pose()`, `get_tcp_offset()`,
//!   `get_actual_tool_flange_pose()`, `get_actual_joint_positions()`,
//!   `get_target_joint_positions()`, `set_tcp(pose)`.
//! - Registers: `read_input_{boolean,integer,float}_register(i)`,
//!   `read_output_{boolean,integer,float}_register(i)`,
//!   `write_output_{boolean,integer,float}_register(i, v)` (0–47 and the bits 0–127), and
//!   `rtde_set_watchdog(name, min_frequency, action)`.
//! - Other: `sleep(t)`, `sync()`, `textmsg(a, b="")`, `set_payload`, `set_target_payload`,
//!   `get_target_payload`, `get_target_payload_cog`, `get_steptime`, `is_steady`,
//!   `force_mode_set_gain_scaling`, `force_mode_set_damping`, and the math helpers `d2r`,
//!   `r2d`, `sqrt`, `sin`, `cos`, `tan`, `fabs`, `floor`, `ceil`, `norm`, `to_str`.
//! - URScript functions the mock does not simulate (force mode, speedl, servoc, freedrive,
//!   tool contact, …) compile and fail with a RUNTIME_EXCEPTION where they are called.
//!
//! Errors are what a controller reports as RUNTIME_EXCEPTION: a syntax error, a name that is
//! not a built-in or a function of the program (found before the program starts, as a
//! controller's compiler does), or a runtime type or value error, each with its line and
//! column (1-based).

mod builtins;
mod interp;
mod lexer;
mod parser;

pub use interp::{Interp, StepOutcome, Value};
pub use parser::{parse, Function, Program};

use hp_arm::Joints;

/// A position in a script: 1-based line and column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Pos {
    /// Line, from 1.
    pub line: u32,
    /// Column, from 1.
    pub col: u32,
}

/// What kind of script error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScriptErrorKind {
    /// The text does not parse.
    Syntax,
    /// A called function is not known.
    NameNotFound,
    /// A value of the wrong type.
    Type,
    /// Any other runtime failure (bad argument, index out of range, robot refused).
    Runtime,
}

/// A script error with its position, as a RUNTIME_EXCEPTION carries it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {}, column {}: {}", pos.line, pos.col, self.controller_text())]
pub struct ScriptError {
    /// What kind.
    pub kind: ScriptErrorKind,
    /// Where.
    pub pos: Pos,
    /// Details.
    pub message: String,
}

impl ScriptError {
    pub(crate) fn syntax(pos: Pos, message: String) -> Self {
        ScriptError {
            kind: ScriptErrorKind::Syntax,
            pos,
            message,
        }
    }

    pub(crate) fn type_error(pos: Pos, message: String) -> Self {
        ScriptError {
            kind: ScriptErrorKind::Type,
            pos,
            message,
        }
    }

    pub(crate) fn runtime(pos: Pos, message: String) -> Self {
        ScriptError {
            kind: ScriptErrorKind::Runtime,
            pos,
            message,
        }
    }

    /// The text of the RUNTIME_EXCEPTION, in the controller's style
    /// (`syntax_error_on_line:3:…`, `compile_error_name_not_found:foo:`, `type_error:…`).
    pub fn controller_text(&self) -> String {
        match self.kind {
            ScriptErrorKind::Syntax => {
                format!("syntax_error_on_line:{}:{}", self.pos.line, self.message)
            }
            ScriptErrorKind::NameNotFound => {
                format!("compile_error_name_not_found:{}:", self.message)
            }
            ScriptErrorKind::Type => format!("type_error:{}", self.message),
            ScriptErrorKind::Runtime => format!("runtime_error:{}", self.message),
        }
    }
}

/// Which register bank a register call addresses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RegisterKind {
    /// Boolean registers 0–127.
    Bool,
    /// Integer registers 0–47.
    Int,
    /// Float registers 0–47.
    Float,
}

/// What the interpreter needs from the controller. Errors are messages; the interpreter adds
/// the position.
pub trait ScriptHost {
    /// Starts a joint move (rad, rad/s², rad/s, s, m).
    fn movej(&mut self, q: Joints, a: f64, v: f64, t: f64, r: f64) -> Result<(), String>;
    /// Decelerates the current move (rad/s²).
    fn stopj(&mut self, a: f64) -> Result<(), String>;
    /// Whether a move is under way.
    fn is_moving(&self) -> bool;
    /// Whether a move with a blend radius may hand over to the next one: a controller blends
    /// once the move it is in starts to decelerate. A host without blends waits for rest.
    fn blend_ready(&self) -> bool {
        !self.is_moving()
    }
    /// Controller time (s).
    fn now(&self) -> f64;
    /// Controller tick count.
    fn tick(&self) -> u64;
    /// Measured joint positions (rad).
    fn actual_q(&self) -> Joints;
    /// Commanded joint positions (rad).
    fn target_q(&self) -> Joints;
    /// The TCP pose from the controller's kinematics (m, axis-angle rad).
    fn actual_tcp_pose(&self) -> [f64; 6];
    /// Sets the TCP offset (flange → TCP; m, axis-angle rad).
    fn set_tcp(&mut self, pose: [f64; 6]);
    /// A text message for the log and the primary interface.
    fn textmsg(&mut self, text: String);
    /// Reads an input (`output == false`) or output register.
    fn read_register(&self, kind: RegisterKind, output: bool, index: i64) -> Result<Value, String>;
    /// Writes an output register.
    fn write_register(
        &mut self,
        kind: RegisterKind,
        index: i64,
        value: &Value,
    ) -> Result<(), String>;
    /// Starts a straight tool line to `pose` (m, axis-angle; m/s², m/s, s, m).
    fn movel(&mut self, pose: [f64; 6], a: f64, v: f64, t: f64, r: f64) -> Result<(), String> {
        let _ = (pose, a, v, t, r);
        Err("movel is not supported by this controller".into())
    }
    /// Decelerates a tool-space move (m/s²).
    fn stopl(&mut self, a: f64) -> Result<(), String> {
        let _ = a;
        Err("stopl is not supported by this controller".into())
    }
    /// Accelerates the joints to `qd` (rad/s) with `a` (rad/s²), until the next command.
    fn speedj(&mut self, qd: Joints, a: f64) -> Result<(), String> {
        let _ = (qd, a);
        Err("speedj is not supported by this controller".into())
    }
    /// Tracks the joint target `q` (rad) with a lookahead time (s) and a gain.
    fn servoj(&mut self, q: Joints, lookahead_time: f64, gain: f64) -> Result<(), String> {
        let _ = (q, lookahead_time, gain);
        Err("servoj is not supported by this controller".into())
    }
    /// Joints that put the TCP at `pose`, nearest `qnear` (the current joints by default).
    fn inverse_kin(&self, pose: [f64; 6], qnear: Option<Joints>) -> Result<Joints, String> {
        let _ = (pose, qnear);
        Err("get_inverse_kin is not supported by this controller".into())
    }
    /// The TCP pose at `q`, with `tcp` or the active TCP offset.
    fn forward_kin(&self, q: Joints, tcp: Option<[f64; 6]>) -> Result<[f64; 6], String> {
        let _ = (q, tcp);
        Err("get_forward_kin is not supported by this controller".into())
    }
    /// The TCP pose of the commanded joints.
    fn target_tcp_pose(&self) -> [f64; 6] {
        self.actual_tcp_pose()
    }
    /// The active TCP offset.
    fn tcp_offset(&self) -> [f64; 6] {
        [0.0; 6]
    }
    /// The controller period (s).
    fn period_s(&self) -> f64 {
        0.002
    }
    /// Sets the payload (kg, centre of gravity m).
    fn set_payload(&mut self, mass_kg: f64, cog: Option<[f64; 3]>) -> Result<(), String> {
        let _ = (mass_kg, cog);
        Err("set_payload is not supported by this controller".into())
    }
    /// The payload: mass (kg) and centre of gravity (m).
    fn payload(&self) -> (f64, [f64; 3]) {
        (0.0, [0.0; 3])
    }
    /// A protective stop asked for by the program: the program ends.
    fn protective_stop(&mut self) -> Result<(), String> {
        Err("protective_stop is not supported by this controller".into())
    }
    /// Arms the RTDE watchdog on input `variable` (at least `min_frequency_hz` updates).
    fn set_watchdog(
        &mut self,
        variable: &str,
        min_frequency_hz: f64,
        action: &str,
    ) -> Result<(), String> {
        let _ = (variable, min_frequency_hz, action);
        Err("rtde_set_watchdog is not supported by this controller".into())
    }
}

/// Parses `src` and checks every called name, as a controller compiles before it runs.
pub fn compile(src: &str) -> Result<Program, ScriptError> {
    let program = parse(src)?;
    interp::check_names(&program)?;
    Ok(program)
}
