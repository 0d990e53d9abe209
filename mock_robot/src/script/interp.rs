//! The stepped interpreter: the controller calls [`Interp::step`] once per tick; blocking
//! built-ins (movej, stopj, sleep, sync) suspend the program until their condition holds, so
//! a program runs on simulated time and never on a thread of its own.

use std::collections::HashMap;
use std::fmt;
use std::sync::Arc;

use super::parser::{Arg, BinOp, Block, Expr, ExprKind, Program, Stmt, StmtKind};
use super::{Pos, RegisterKind, ScriptError, ScriptErrorKind, ScriptHost};

/// Statements run per tick at most; a loop that uses no time resumes on the next tick.
const BUDGET_PER_TICK: usize = 1000;

/// Nesting depth of blocks at most, so no script can exhaust memory.
const MAX_DEPTH: usize = 256;

/// Lists nested at most this deep, and holding at most this many values in all, so no
/// script can exhaust memory or the stack (`x = [x, x]` in a loop).
const MAX_LIST_DEPTH: usize = 16;
const MAX_LIST_VALUES: usize = 100_000;

/// (nesting depth, number of values) of a value.
fn shape(v: &Value) -> (usize, usize) {
    match v {
        Value::List(items) => {
            let mut depth = 0;
            let mut count = 1;
            for item in items {
                let (d, c) = shape(item);
                depth = depth.max(d);
                count += c;
            }
            (depth + 1, count)
        }
        _ => (0, 1),
    }
}

/// A URScript value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// Integer.
    Int(i64),
    /// Float.
    Float(f64),
    /// Boolean.
    Bool(bool),
    /// String.
    Str(String),
    /// List.
    List(Vec<Value>),
    /// Pose (m, axis-angle rad).
    Pose([f64; 6]),
    /// What a call without a result returns.
    None,
}

impl Value {
    fn type_name(&self) -> &'static str {
        match self {
            Value::Int(_) => "int",
            Value::Float(_) => "float",
            Value::Bool(_) => "bool",
            Value::Str(_) => "string",
            Value::List(_) => "list",
            Value::Pose(_) => "pose",
            Value::None => "none",
        }
    }

    /// The number as f64, for ints and floats.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Value::Int(v) => Some(*v as f64),
            Value::Float(v) => Some(*v),
            _ => None,
        }
    }
}

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Value::Int(v) => write!(f, "{v}"),
            Value::Float(v) => write!(f, "{v:?}"),
            Value::Bool(true) => f.write_str("True"),
            Value::Bool(false) => f.write_str("False"),
            Value::Str(s) => f.write_str(s),
            Value::List(items) => {
                f.write_str("[")?;
                for (i, v) in items.iter().enumerate() {
                    if i > 0 {
                        f.write_str(", ")?;
                    }
                    write!(f, "{v}")?;
                }
                f.write_str("]")
            }
            Value::Pose(p) => write!(
                f,
                "p[{}, {}, {}, {}, {}, {}]",
                p[0], p[1], p[2], p[3], p[4], p[5]
            ),
            Value::None => f.write_str("None"),
        }
    }
}

/// What one step of a program did.
#[derive(Debug, Clone, PartialEq)]
pub enum StepOutcome {
    /// Still running (or waiting).
    Running,
    /// Ran to its end (or `halt`).
    Finished,
    /// Stopped by an error.
    Error(ScriptError),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Wait {
    Motion,
    /// A move with a blend radius: until the next move may blend in.
    Blend,
    Until(f64),
    AfterTick(u64),
}

#[derive(Debug, Clone)]
struct Frame {
    block: Block,
    pc: usize,
    cond: Option<Arc<Expr>>,
}

enum Flow {
    Next,
    Wait(Wait),
    Halt,
}

/// A running program.
#[derive(Debug, Clone)]
pub struct Interp {
    name: String,
    secondary: bool,
    frames: Vec<Frame>,
    vars: HashMap<String, Value>,
    wait: Option<Wait>,
    done: bool,
    line: u32,
}

/// A built-in: its parameters (name, default) and whether it suspends the program.
struct Builtin {
    name: &'static str,
    params: &'static [(&'static str, Option<f64>)],
    blocking: bool,
}

const fn b(
    name: &'static str,
    params: &'static [(&'static str, Option<f64>)],
    blocking: bool,
) -> Builtin {
    Builtin {
        name,
        params,
        blocking,
    }
}

const BUILTINS: &[Builtin] = &[
    b(
        "movej",
        &[
            ("q", None),
            ("a", Some(1.4)),
            ("v", Some(1.05)),
            ("t", Some(0.0)),
            ("r", Some(0.0)),
        ],
        true,
    ),
    b("stopj", &[("a", None)], true),
    b("sleep", &[("t", None)], true),
    b("sync", &[], true),
    b("textmsg", &[("s1", None), ("s2", Some(f64::NAN))], false),
    b("set_tcp", &[("pose", None)], false),
    b("get_actual_joint_positions", &[], false),
    b("get_target_joint_positions", &[], false),
    b("get_actual_tcp_pose", &[], false),
    b("read_input_boolean_register", &[("address", None)], false),
    b("read_input_integer_register", &[("address", None)], false),
    b("read_input_float_register", &[("address", None)], false),
    b("read_output_boolean_register", &[("address", None)], false),
    b("read_output_integer_register", &[("address", None)], false),
    b("read_output_float_register", &[("address", None)], false),
    b(
        "write_output_boolean_register",
        &[("address", None), ("value", None)],
        false,
    ),
    b(
        "write_output_integer_register",
        &[("address", None), ("value", None)],
        false,
    ),
    b(
        "write_output_float_register",
        &[("address", None), ("value", None)],
        false,
    ),
    b("d2r", &[("d", None)], false),
    b("r2d", &[("r", None)], false),
    b("sqrt", &[("f", None)], false),
    b("sin", &[("f", None)], false),
    b("cos", &[("f", None)], false),
    b("tan", &[("f", None)], false),
    b("fabs", &[("f", None)], false),
    b("floor", &[("f", None)], false),
    b("ceil", &[("f", None)], false),
    b("norm", &[("a", None)], false),
    b("to_str", &[("val", None)], false),
];

fn builtin(name: &str) -> Option<&'static Builtin> {
    BUILTINS.iter().find(|b| b.name == name)
}

/// Checks that every call names a built-in, before the program starts.
pub(crate) fn check_names(program: &Program) -> Result<(), ScriptError> {
    fn expr(e: &Expr) -> Result<(), ScriptError> {
        match &e.kind {
            ExprKind::Call(name, args) => {
                if builtin(name).is_none() {
                    return Err(ScriptError {
                        kind: ScriptErrorKind::NameNotFound,
                        pos: e.pos,
                        message: name.clone(),
                    });
                }
                args.iter().try_for_each(|a| expr(&a.value))
            }
            ExprKind::List(items) | ExprKind::Pose(items) => items.iter().try_for_each(expr),
            ExprKind::Neg(x) | ExprKind::Not(x) => expr(x),
            ExprKind::Binary(_, l, r) | ExprKind::Index(l, r) => {
                expr(l)?;
                expr(r)
            }
            _ => Ok(()),
        }
    }
    fn block(stmts: &[Stmt]) -> Result<(), ScriptError> {
        for s in stmts {
            match &s.kind {
                StmtKind::Assign { index, value, .. } => {
                    if let Some(i) = index {
                        expr(i)?;
                    }
                    expr(value)?;
                }
                StmtKind::Expr(e) => expr(e)?,
                StmtKind::If {
                    branches,
                    otherwise,
                } => {
                    for (c, body) in branches {
                        expr(c)?;
                        block(body)?;
                    }
                    if let Some(o) = otherwise {
                        block(o)?;
                    }
                }
                StmtKind::While { cond, body } => {
                    expr(cond)?;
                    block(body)?;
                }
                _ => {}
            }
        }
        Ok(())
    }
    block(&program.body)
}

impl Interp {
    /// A program ready to run from its first statement.
    pub fn new(program: &Program) -> Interp {
        Interp {
            name: program.name.clone(),
            secondary: program.secondary,
            frames: vec![Frame {
                block: program.body.clone(),
                pc: 0,
                cond: None,
            }],
            vars: HashMap::new(),
            wait: None,
            done: false,
            line: 0,
        }
    }

    /// The program's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Whether it is a `sec` program.
    pub fn is_secondary(&self) -> bool {
        self.secondary
    }

    /// The line of the statement running now (0 before the first).
    pub fn line(&self) -> u32 {
        self.line
    }

    /// A variable's value, for tests and the truth port.
    pub fn var(&self, name: &str) -> Option<&Value> {
        self.vars.get(name)
    }

    /// Runs until the program waits, ends, fails or has used this tick's budget.
    pub fn step(&mut self, host: &mut dyn ScriptHost) -> StepOutcome {
        if self.done {
            return StepOutcome::Finished;
        }
        if let Some(w) = self.wait {
            let waiting = match w {
                Wait::Motion => host.is_moving(),
                Wait::Blend => !host.blend_ready(),
                Wait::Until(t) => host.now() < t - 1e-9,
                Wait::AfterTick(n) => host.tick() <= n,
            };
            if waiting {
                return StepOutcome::Running;
            }
            self.wait = None;
        }
        for _ in 0..BUDGET_PER_TICK {
            let Some(frame) = self.frames.last_mut() else {
                self.done = true;
                return StepOutcome::Finished;
            };
            if frame.pc >= frame.block.len() {
                match frame.cond.clone() {
                    Some(cond) => match self.condition(&cond, host) {
                        Ok(true) => {
                            if let Some(f) = self.frames.last_mut() {
                                f.pc = 0;
                            }
                        }
                        Ok(false) => {
                            self.frames.pop();
                        }
                        Err(e) => return self.fail(e),
                    },
                    None => {
                        self.frames.pop();
                    }
                }
                continue;
            }
            let block = frame.block.clone();
            frame.pc += 1;
            let stmt = &block[frame.pc - 1];
            self.line = stmt.pos.line;
            match self.exec(stmt, host) {
                Ok(Flow::Next) => {}
                Ok(Flow::Wait(w)) => {
                    self.wait = Some(w);
                    return StepOutcome::Running;
                }
                Ok(Flow::Halt) => {
                    self.done = true;
                    return StepOutcome::Finished;
                }
                Err(e) => return self.fail(e),
            }
        }
        StepOutcome::Running
    }

    fn fail(&mut self, e: ScriptError) -> StepOutcome {
        self.done = true;
        StepOutcome::Error(e)
    }

    fn condition(&mut self, cond: &Expr, host: &mut dyn ScriptHost) -> Result<bool, ScriptError> {
        match self.eval(cond, host)? {
            Value::Bool(b) => Ok(b),
            other => Err(ScriptError::type_error(
                cond.pos,
                format!("condition is {}, not bool", other.type_name()),
            )),
        }
    }

    fn push(&mut self, block: Block, cond: Option<Arc<Expr>>, pos: Pos) -> Result<(), ScriptError> {
        if self.frames.len() >= MAX_DEPTH {
            return Err(ScriptError::runtime(pos, "blocks nested too deep".into()));
        }
        self.frames.push(Frame { block, pc: 0, cond });
        Ok(())
    }

    fn exec(&mut self, stmt: &Stmt, host: &mut dyn ScriptHost) -> Result<Flow, ScriptError> {
        match &stmt.kind {
            StmtKind::Assign { name, index, value } => {
                let v = self.eval(value, host)?;
                match index {
                    None => {
                        self.vars.insert(name.clone(), v);
                    }
                    Some(ix) => {
                        let i = self.eval(ix, host)?;
                        let Some(target) = self.vars.get_mut(name) else {
                            return Err(name_not_found(stmt.pos, name));
                        };
                        set_element(target, &i, v, ix.pos)?;
                    }
                }
                Ok(Flow::Next)
            }
            StmtKind::Expr(e) => match &e.kind {
                ExprKind::Call(name, args) => {
                    let (value, wait) = self.call(name, args, e.pos, true, host)?;
                    drop(value);
                    Ok(wait.map_or(Flow::Next, Flow::Wait))
                }
                _ => {
                    self.eval(e, host)?;
                    Ok(Flow::Next)
                }
            },
            StmtKind::If {
                branches,
                otherwise,
            } => {
                for (cond, body) in branches {
                    if self.condition(cond, host)? {
                        self.push(body.clone(), None, stmt.pos)?;
                        return Ok(Flow::Next);
                    }
                }
                if let Some(body) = otherwise {
                    self.push(body.clone(), None, stmt.pos)?;
                }
                Ok(Flow::Next)
            }
            StmtKind::While { cond, body } => {
                if self.condition(cond, host)? {
                    self.push(body.clone(), Some(cond.clone()), stmt.pos)?;
                }
                Ok(Flow::Next)
            }
            StmtKind::Break | StmtKind::Continue => {
                let is_break = matches!(stmt.kind, StmtKind::Break);
                while let Some(top) = self.frames.last_mut() {
                    if top.cond.is_some() {
                        if is_break {
                            self.frames.pop();
                        } else {
                            top.pc = top.block.len();
                        }
                        return Ok(Flow::Next);
                    }
                    if self.frames.len() == 1 {
                        break;
                    }
                    self.frames.pop();
                }
                Err(ScriptError::syntax(
                    stmt.pos,
                    format!(
                        "{} outside a loop",
                        if is_break { "break" } else { "continue" }
                    ),
                ))
            }
            StmtKind::Halt => Ok(Flow::Halt),
            StmtKind::Pass => Ok(Flow::Next),
        }
    }

    fn eval(&mut self, e: &Expr, host: &mut dyn ScriptHost) -> Result<Value, ScriptError> {
        Ok(match &e.kind {
            ExprKind::Int(v) => Value::Int(*v),
            ExprKind::Float(v) => Value::Float(*v),
            ExprKind::Bool(v) => Value::Bool(*v),
            ExprKind::Str(s) => Value::Str(s.clone()),
            ExprKind::List(items) => {
                let mut out = Vec::with_capacity(items.len());
                for item in items {
                    out.push(self.eval(item, host)?);
                }
                let list = Value::List(out);
                let (depth, count) = shape(&list);
                if depth > MAX_LIST_DEPTH || count > MAX_LIST_VALUES {
                    return Err(ScriptError::runtime(
                        e.pos,
                        format!(
                            "list too large ({count} values, depth {depth}; at most \
                             {MAX_LIST_VALUES} values, depth {MAX_LIST_DEPTH})"
                        ),
                    ));
                }
                list
            }
            ExprKind::Pose(items) => {
                if items.len() != 6 {
                    return Err(ScriptError::type_error(
                        e.pos,
                        format!("a pose has 6 elements, not {}", items.len()),
                    ));
                }
                let mut p = [0.0; 6];
                for (slot, item) in p.iter_mut().zip(items) {
                    let v = self.eval(item, host)?;
                    *slot = number(&v, item.pos)?;
                }
                Value::Pose(p)
            }
            ExprKind::Var(name) => match self.vars.get(name) {
                Some(v) => v.clone(),
                None => return Err(name_not_found(e.pos, name)),
            },
            ExprKind::Neg(x) => match self.eval(x, host)? {
                Value::Int(v) => Value::Int(v.wrapping_neg()),
                Value::Float(v) => Value::Float(-v),
                Value::Pose(p) => Value::Pose(p.map(|v| -v)),
                other => {
                    return Err(ScriptError::type_error(
                        e.pos,
                        format!("cannot negate {}", other.type_name()),
                    ))
                }
            },
            ExprKind::Not(x) => match self.eval(x, host)? {
                Value::Bool(v) => Value::Bool(!v),
                other => {
                    return Err(ScriptError::type_error(
                        e.pos,
                        format!("not of {}", other.type_name()),
                    ))
                }
            },
            ExprKind::Binary(op, l, r) => {
                let lv = self.eval(l, host)?;
                // and/or short-circuit, as in URScript.
                match (op, &lv) {
                    (BinOp::And, Value::Bool(false)) => return Ok(Value::Bool(false)),
                    (BinOp::Or, Value::Bool(true)) => return Ok(Value::Bool(true)),
                    _ => {}
                }
                let rv = self.eval(r, host)?;
                binary(*op, lv, rv, e.pos)?
            }
            ExprKind::Index(base, ix) => {
                let bv = self.eval(base, host)?;
                let iv = self.eval(ix, host)?;
                get_element(&bv, &iv, ix.pos)?
            }
            ExprKind::Call(name, args) => self.call(name, args, e.pos, false, host)?.0,
        })
    }

    /// Calls a built-in. In an expression (`statement == false`) a blocking built-in is a
    /// type error, because it returns no value.
    fn call(
        &mut self,
        name: &str,
        args: &[Arg],
        pos: Pos,
        statement: bool,
        host: &mut dyn ScriptHost,
    ) -> Result<(Value, Option<Wait>), ScriptError> {
        let Some(def) = builtin(name) else {
            return Err(ScriptError {
                kind: ScriptErrorKind::NameNotFound,
                pos,
                message: name.to_string(),
            });
        };
        if def.blocking && !statement {
            return Err(ScriptError::type_error(
                pos,
                format!("{name} returns no value"),
            ));
        }
        // Bind positional, then named arguments.
        let mut bound: Vec<Option<(Value, Pos)>> = vec![None; def.params.len()];
        let mut positional = 0;
        for arg in args {
            let slot = match &arg.name {
                None => {
                    let s = positional;
                    positional += 1;
                    s
                }
                Some(n) => match def.params.iter().position(|(p, _)| p == n) {
                    Some(s) => s,
                    None => {
                        return Err(ScriptError::runtime(
                            arg.value.pos,
                            format!("{name} has no argument {n}"),
                        ))
                    }
                },
            };
            if slot >= def.params.len() {
                return Err(ScriptError::runtime(
                    arg.value.pos,
                    format!("{name} takes {} arguments", def.params.len()),
                ));
            }
            let v = self.eval(&arg.value, host)?;
            bound[slot] = Some((v, arg.value.pos));
        }
        let mut values = Vec::with_capacity(def.params.len());
        for ((pname, default), slot) in def.params.iter().zip(bound) {
            match (slot, default) {
                (Some(v), _) => values.push(v),
                (None, Some(d)) => values.push((Value::Float(*d), pos)),
                (None, None) => {
                    return Err(ScriptError::runtime(
                        pos,
                        format!("{name}: missing argument {pname}"),
                    ))
                }
            }
        }
        let num = |i: usize| -> Result<f64, ScriptError> { number(&values[i].0, values[i].1) };
        let host_err = |m: String| ScriptError::runtime(pos, format!("{name}: {m}"));
        let none = Ok((Value::None, None));
        match name {
            "movej" => {
                let q = joints(&values[0].0, values[0].1)?;
                let (a, v, t, r) = (num(1)?, num(2)?, num(3)?, num(4)?);
                host.movej(q, a, v, t, r).map_err(host_err)?;
                let wait = if r > 0.0 { Wait::Blend } else { Wait::Motion };
                Ok((Value::None, Some(wait)))
            }
            "stopj" => {
                host.stopj(num(0)?).map_err(host_err)?;
                Ok((Value::None, Some(Wait::Motion)))
            }
            "sleep" => {
                let t = num(0)?;
                if !t.is_finite() || t < 0.0 {
                    return Err(host_err(format!("bad time {t}")));
                }
                Ok((Value::None, Some(Wait::Until(host.now() + t))))
            }
            "sync" => Ok((Value::None, Some(Wait::AfterTick(host.tick())))),
            "textmsg" => {
                let mut text = values[0].0.to_string();
                if !matches!(values[1].0, Value::Float(f) if f.is_nan()) {
                    text.push_str(&values[1].0.to_string());
                }
                host.textmsg(text);
                none
            }
            "set_tcp" => match &values[0].0 {
                Value::Pose(p) if p.iter().all(|v| v.is_finite()) => {
                    host.set_tcp(*p);
                    none
                }
                other => Err(ScriptError::type_error(
                    values[0].1,
                    format!("set_tcp needs a finite pose, not {}", other.type_name()),
                )),
            },
            "get_actual_joint_positions" => Ok((joint_list(host.actual_q()), None)),
            "get_target_joint_positions" => Ok((joint_list(host.target_q()), None)),
            "get_actual_tcp_pose" => Ok((Value::Pose(host.actual_tcp_pose()), None)),
            n if n.starts_with("read_") => {
                let output = n.starts_with("read_output");
                let kind = register_kind(n);
                let index = integer(&values[0].0, values[0].1)?;
                let v = host.read_register(kind, output, index).map_err(host_err)?;
                Ok((v, None))
            }
            n if n.starts_with("write_output") => {
                let kind = register_kind(n);
                let index = integer(&values[0].0, values[0].1)?;
                host.write_register(kind, index, &values[1].0)
                    .map_err(|m| ScriptError::type_error(values[1].1, format!("{name}: {m}")))?;
                none
            }
            "d2r" => Ok((Value::Float(num(0)?.to_radians()), None)),
            "r2d" => Ok((Value::Float(num(0)?.to_degrees()), None)),
            "sqrt" => {
                let x = num(0)?;
                if x < 0.0 {
                    return Err(host_err(format!("negative argument {x}")));
                }
                Ok((Value::Float(x.sqrt()), None))
            }
            "sin" => Ok((Value::Float(num(0)?.sin()), None)),
            "cos" => Ok((Value::Float(num(0)?.cos()), None)),
            "tan" => Ok((Value::Float(num(0)?.tan()), None)),
            "fabs" => Ok((Value::Float(num(0)?.abs()), None)),
            "floor" => Ok((Value::Int(num(0)?.floor() as i64), None)),
            "ceil" => Ok((Value::Int(num(0)?.ceil() as i64), None)),
            "norm" => {
                let n = match &values[0].0 {
                    Value::List(items) => {
                        let mut s = 0.0;
                        for item in items {
                            let x = number(item, values[0].1)?;
                            s += x * x;
                        }
                        s.sqrt()
                    }
                    Value::Pose(p) => p.iter().map(|x| x * x).sum::<f64>().sqrt(),
                    other => number(other, values[0].1)?.abs(),
                };
                Ok((Value::Float(n), None))
            }
            "to_str" => Ok((Value::Str(values[0].0.to_string()), None)),
            _ => Err(ScriptError {
                kind: ScriptErrorKind::NameNotFound,
                pos,
                message: name.to_string(),
            }),
        }
    }
}

fn register_kind(name: &str) -> RegisterKind {
    if name.contains("boolean") {
        RegisterKind::Bool
    } else if name.contains("integer") {
        RegisterKind::Int
    } else {
        RegisterKind::Float
    }
}

fn name_not_found(pos: Pos, name: &str) -> ScriptError {
    ScriptError {
        kind: ScriptErrorKind::NameNotFound,
        pos,
        message: name.to_string(),
    }
}

fn number(v: &Value, pos: Pos) -> Result<f64, ScriptError> {
    v.as_f64().ok_or_else(|| {
        ScriptError::type_error(pos, format!("expected a number, got {}", v.type_name()))
    })
}

fn integer(v: &Value, pos: Pos) -> Result<i64, ScriptError> {
    match v {
        Value::Int(i) => Ok(*i),
        other => Err(ScriptError::type_error(
            pos,
            format!("expected an int, got {}", other.type_name()),
        )),
    }
}

fn joints(v: &Value, pos: Pos) -> Result<hp_arm::Joints, ScriptError> {
    match v {
        Value::List(items) if items.len() == 6 => {
            let mut q = [0.0; 6];
            for (slot, item) in q.iter_mut().zip(items) {
                *slot = number(item, pos)?;
                if !slot.is_finite() {
                    return Err(ScriptError::runtime(
                        pos,
                        "joint value is not finite".into(),
                    ));
                }
            }
            Ok(q)
        }
        Value::List(items) => Err(ScriptError::type_error(
            pos,
            format!("expected 6 joint values, got {}", items.len()),
        )),
        Value::Pose(_) => Err(ScriptError::runtime(
            pos,
            "movej to a pose needs inverse kinematics, which this controller subset lacks".into(),
        )),
        other => Err(ScriptError::type_error(
            pos,
            format!(
                "expected a list of 6 joint values, got {}",
                other.type_name()
            ),
        )),
    }
}

fn joint_list(q: hp_arm::Joints) -> Value {
    Value::List(q.iter().map(|v| Value::Float(*v)).collect())
}

fn index_of(len: usize, i: &Value, pos: Pos) -> Result<usize, ScriptError> {
    let i = integer(i, pos)?;
    if i < 0 || i as usize >= len {
        return Err(ScriptError::runtime(
            pos,
            format!("index {i} out of range 0..{len}"),
        ));
    }
    Ok(i as usize)
}

fn get_element(base: &Value, i: &Value, pos: Pos) -> Result<Value, ScriptError> {
    match base {
        Value::List(items) => Ok(items[index_of(items.len(), i, pos)?].clone()),
        Value::Pose(p) => Ok(Value::Float(p[index_of(6, i, pos)?])),
        other => Err(ScriptError::type_error(
            pos,
            format!("cannot index {}", other.type_name()),
        )),
    }
}

fn set_element(base: &mut Value, i: &Value, v: Value, pos: Pos) -> Result<(), ScriptError> {
    match base {
        Value::List(items) => {
            let k = index_of(items.len(), i, pos)?;
            items[k] = v;
            Ok(())
        }
        Value::Pose(p) => {
            let k = index_of(6, i, pos)?;
            p[k] = number(&v, pos)?;
            Ok(())
        }
        other => Err(ScriptError::type_error(
            pos,
            format!("cannot index {}", other.type_name()),
        )),
    }
}

fn binary(op: BinOp, l: Value, r: Value, pos: Pos) -> Result<Value, ScriptError> {
    use Value::*;
    let mismatch = |l: &Value, r: &Value| {
        ScriptError::type_error(
            pos,
            format!("{:?} of {} and {}", op, l.type_name(), r.type_name()),
        )
    };
    Ok(match op {
        BinOp::And | BinOp::Or => match (&l, &r) {
            (Bool(a), Bool(b)) => Bool(if op == BinOp::And { *a && *b } else { *a || *b }),
            _ => return Err(mismatch(&l, &r)),
        },
        BinOp::Eq | BinOp::Ne => {
            let eq = match (&l, &r) {
                (Int(_) | Float(_), Int(_) | Float(_)) => l.as_f64() == r.as_f64(),
                _ if l.type_name() == r.type_name() => l == r,
                _ => return Err(mismatch(&l, &r)),
            };
            Bool(if op == BinOp::Eq { eq } else { !eq })
        }
        BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge => {
            let (Some(a), Some(b)) = (l.as_f64(), r.as_f64()) else {
                return Err(mismatch(&l, &r));
            };
            Bool(match op {
                BinOp::Lt => a < b,
                BinOp::Le => a <= b,
                BinOp::Gt => a > b,
                _ => a >= b,
            })
        }
        BinOp::Add | BinOp::Sub | BinOp::Mul | BinOp::Div | BinOp::Rem => match (&l, &r) {
            (Int(a), Int(b)) => match op {
                BinOp::Add => Int(a.wrapping_add(*b)),
                BinOp::Sub => Int(a.wrapping_sub(*b)),
                BinOp::Mul => Int(a.wrapping_mul(*b)),
                BinOp::Div | BinOp::Rem if *b == 0 => {
                    return Err(ScriptError::runtime(pos, "division by zero".into()))
                }
                BinOp::Div => Float(*a as f64 / *b as f64),
                _ => Int(a.wrapping_rem(*b)),
            },
            (Int(_) | Float(_), Int(_) | Float(_)) => {
                let (a, b) = (l.as_f64().unwrap_or(0.0), r.as_f64().unwrap_or(0.0));
                match op {
                    BinOp::Add => Float(a + b),
                    BinOp::Sub => Float(a - b),
                    BinOp::Mul => Float(a * b),
                    BinOp::Div | BinOp::Rem if b == 0.0 => {
                        return Err(ScriptError::runtime(pos, "division by zero".into()))
                    }
                    BinOp::Div => Float(a / b),
                    _ => Float(a % b),
                }
            }
            (Pose(a), Pose(b)) if matches!(op, BinOp::Add | BinOp::Sub) => {
                let s = if op == BinOp::Add { 1.0 } else { -1.0 };
                Pose(std::array::from_fn(|i| a[i] + s * b[i]))
            }
            _ => return Err(mismatch(&l, &r)),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::super::compile;
    use super::*;

    /// A host with instant bookkeeping: movej takes `move_ticks` ticks.
    struct TestHost {
        tick: u64,
        q: hp_arm::Joints,
        moving_until: u64,
        moves: Vec<(hp_arm::Joints, f64, f64, f64)>,
        messages: Vec<String>,
        in_int: Vec<i32>,
        out_int: Vec<i32>,
        out_float: Vec<f64>,
        tcp: [f64; 6],
    }

    impl Default for TestHost {
        fn default() -> Self {
            TestHost {
                tick: 0,
                q: [0.0; 6],
                moving_until: 0,
                moves: Vec::new(),
                messages: Vec::new(),
                in_int: vec![0; 48],
                out_int: vec![0; 48],
                out_float: vec![0.0; 48],
                tcp: [0.0; 6],
            }
        }
    }

    impl ScriptHost for TestHost {
        fn movej(
            &mut self,
            q: hp_arm::Joints,
            a: f64,
            v: f64,
            t: f64,
            _r: f64,
        ) -> Result<(), String> {
            if a <= 0.0 {
                return Err(format!("bad acceleration {a}"));
            }
            self.moves.push((q, a, v, t));
            self.q = q;
            self.moving_until = self.tick + 10;
            Ok(())
        }
        fn stopj(&mut self, _a: f64) -> Result<(), String> {
            self.moving_until = self.tick;
            Ok(())
        }
        fn is_moving(&self) -> bool {
            self.tick < self.moving_until
        }
        fn now(&self) -> f64 {
            self.tick as f64 * 0.002
        }
        fn tick(&self) -> u64 {
            self.tick
        }
        fn actual_q(&self) -> hp_arm::Joints {
            self.q
        }
        fn target_q(&self) -> hp_arm::Joints {
            self.q
        }
        fn actual_tcp_pose(&self) -> [f64; 6] {
            [0.1, 0.2, 0.3, 0.0, 0.0, 0.0]
        }
        fn set_tcp(&mut self, pose: [f64; 6]) {
            self.tcp = pose;
        }
        fn textmsg(&mut self, text: String) {
            self.messages.push(text);
        }
        fn read_register(
            &self,
            kind: RegisterKind,
            output: bool,
            index: i64,
        ) -> Result<Value, String> {
            let i = usize::try_from(index)
                .ok()
                .filter(|i| *i < 48)
                .ok_or("bad index")?;
            Ok(match (kind, output) {
                (RegisterKind::Int, false) => Value::Int(self.in_int[i] as i64),
                (RegisterKind::Int, true) => Value::Int(self.out_int[i] as i64),
                (RegisterKind::Float, _) => Value::Float(self.out_float[i]),
                (RegisterKind::Bool, _) => Value::Bool(false),
            })
        }
        fn write_register(
            &mut self,
            kind: RegisterKind,
            index: i64,
            value: &Value,
        ) -> Result<(), String> {
            let i = usize::try_from(index)
                .ok()
                .filter(|i| *i < 48)
                .ok_or("bad index")?;
            match (kind, value) {
                (RegisterKind::Int, Value::Int(v)) => self.out_int[i] = *v as i32,
                (RegisterKind::Float, v) => self.out_float[i] = v.as_f64().ok_or("not a number")?,
                _ => return Err("wrong type".into()),
            }
            Ok(())
        }
    }

    /// Runs `src` to its end (at most `ticks` ticks) and returns the outcome and the host.
    fn run(src: &str, host: &mut TestHost, ticks: u64) -> StepOutcome {
        let program = match compile(src) {
            Ok(p) => p,
            Err(e) => return StepOutcome::Error(e),
        };
        let mut interp = Interp::new(&program);
        for _ in 0..ticks {
            match interp.step(host) {
                StepOutcome::Running => host.tick += 1,
                other => return other,
            }
        }
        StepOutcome::Running
    }

    #[test]
    fn loops_arithmetic_and_registers() {
        let mut host = TestHost::default();
        host.in_int[24] = 3;
        let src = "def prog():\n  n = read_input_integer_register(24)\n  i = 0\n  total = 0.0\n  while i < n:\n    i = i + 1\n    total = total + i * 1.5\n  end\n  write_output_integer_register(24, i)\n  write_output_float_register(24, total)\n  if total > 100:\n    textmsg(\"big\")\n  elif total == 9:\n    textmsg(\"nine \", total)\n  else:\n    textmsg(\"other\")\n  end\nend\n";
        assert_eq!(run(src, &mut host, 10), StepOutcome::Finished);
        assert_eq!(host.out_int[24], 3);
        assert_eq!(host.out_float[24], 9.0);
        assert_eq!(host.messages, vec!["nine 9.0".to_string()]);
    }

    #[test]
    fn movej_blocks_until_the_motion_ends() {
        let mut host = TestHost::default();
        let src = "def m():\n  movej([0.1, 0.2, 0.3, 0.4, 0.5, 0.6], a=2, v=0.5)\n  write_output_integer_register(0, 1)\n  movej(get_actual_joint_positions(), t=1.5)\nend\n";
        let program = compile(src).unwrap();
        let mut interp = Interp::new(&program);
        assert_eq!(interp.step(&mut host), StepOutcome::Running);
        assert_eq!(host.moves.len(), 1);
        assert_eq!(host.moves[0].1, 2.0);
        assert_eq!(host.moves[0].2, 0.5);
        for _ in 0..9 {
            host.tick += 1;
            assert_eq!(interp.step(&mut host), StepOutcome::Running);
            assert_eq!(host.out_int[0], 0, "ran on before the move ended");
        }
        host.tick += 1;
        assert_eq!(interp.step(&mut host), StepOutcome::Running);
        assert_eq!(host.out_int[0], 1);
        assert_eq!(host.moves[1].0, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]);
        assert_eq!(host.moves[1].3, 1.5);
        assert_eq!(host.moves[1].1, 1.4, "default acceleration");
    }

    #[test]
    fn sleep_waits_simulated_time_and_sync_one_tick() {
        let mut host = TestHost::default();
        let program =
            compile("def s():\n  sleep(0.01)\n  sync()\n  textmsg(\"done\")\nend").unwrap();
        let mut interp = Interp::new(&program);
        let mut ticks = 0;
        while interp.step(&mut host) == StepOutcome::Running {
            host.tick += 1;
            ticks += 1;
            assert!(ticks < 100);
        }
        // 0.01 s at 2 ms = 5 ticks, then one sync tick.
        assert_eq!(ticks, 6);
        assert_eq!(host.messages, vec!["done"]);
    }

    #[test]
    fn unknown_function_is_found_before_the_program_runs() {
        let mut host = TestHost::default();
        let out = run(
            "def p():\n  textmsg(\"a\")\n  if False:\n    fly_to_moon(1)\n  end\nend\n",
            &mut host,
            5,
        );
        let StepOutcome::Error(e) = out else {
            panic!("{out:?}")
        };
        assert_eq!(e.kind, ScriptErrorKind::NameNotFound);
        assert_eq!(e.pos, Pos { line: 4, col: 5 });
        assert_eq!(
            e.controller_text(),
            "compile_error_name_not_found:fly_to_moon:"
        );
        assert!(host.messages.is_empty(), "nothing ran");
    }

    #[test]
    fn type_errors_carry_their_position() {
        let mut host = TestHost::default();
        let out = run("def p():\n  x = 1\n  y = x + \"two\"\nend\n", &mut host, 5);
        let StepOutcome::Error(e) = out else {
            panic!("{out:?}")
        };
        assert_eq!(e.kind, ScriptErrorKind::Type);
        assert_eq!(e.pos, Pos { line: 3, col: 9 });
        let out = run("def p():\n  x = sleep(1)\nend\n", &mut host, 5);
        assert!(matches!(
            out,
            StepOutcome::Error(ScriptError {
                kind: ScriptErrorKind::Type,
                ..
            })
        ));
        let out = run("def p():\n  movej([1, 2, 3])\nend\n", &mut host, 5);
        assert!(matches!(
            out,
            StepOutcome::Error(ScriptError {
                kind: ScriptErrorKind::Type,
                pos: Pos { line: 2, col: 9 },
                ..
            })
        ));
        let out = run("def p():\n  if 1:\n    pass\n  end\nend\n", &mut host, 5);
        assert!(matches!(
            out,
            StepOutcome::Error(ScriptError {
                kind: ScriptErrorKind::Type,
                ..
            })
        ));
    }

    #[test]
    fn runtime_errors_from_the_host_and_values() {
        let mut host = TestHost::default();
        let out = run(
            "def p():\n  movej([0,0,0,0,0,0], a=-1)\nend\n",
            &mut host,
            5,
        );
        let StepOutcome::Error(e) = out else {
            panic!("{out:?}")
        };
        assert_eq!(e.kind, ScriptErrorKind::Runtime);
        assert!(e.message.contains("bad acceleration"), "{}", e.message);
        let out = run("def p():\n  q = [1, 2]\n  x = q[2]\nend\n", &mut host, 5);
        assert!(matches!(
            out,
            StepOutcome::Error(ScriptError {
                kind: ScriptErrorKind::Runtime,
                ..
            })
        ));
        let out = run("def p():\n  x = y\nend\n", &mut host, 5);
        assert!(matches!(
            out,
            StepOutcome::Error(ScriptError {
                kind: ScriptErrorKind::NameNotFound,
                ..
            })
        ));
        let out = run("def p():\n  x = 1 / 0\nend\n", &mut host, 5);
        assert!(matches!(
            out,
            StepOutcome::Error(ScriptError {
                kind: ScriptErrorKind::Runtime,
                ..
            })
        ));
    }

    #[test]
    fn break_continue_halt_and_lists() {
        let mut host = TestHost::default();
        let src = "def p():\n  q = [0, 0, 0]\n  i = 0\n  while True:\n    i = i + 1\n    if i == 2:\n      continue\n    end\n    if i > 3:\n      break\n    end\n    q[i - 1] = i\n  end\n  textmsg(q)\n  halt\n  textmsg(\"never\")\nend\n";
        assert_eq!(run(src, &mut host, 10), StepOutcome::Finished);
        assert_eq!(host.messages, vec!["[1, 0, 3]"]);
    }

    #[test]
    fn growing_lists_are_stopped_before_they_exhaust_memory() {
        let mut host = TestHost::default();
        let out = run(
            "def p():\n  x = 1\n  while True:\n    x = [x, x]\n  end\nend\n",
            &mut host,
            100,
        );
        let StepOutcome::Error(e) = out else {
            panic!("{out:?}")
        };
        assert_eq!(e.pos, Pos { line: 4, col: 9 });
        assert!(e.message.contains("too large"), "{}", e.message);
    }

    #[test]
    fn a_busy_loop_yields_to_the_next_tick() {
        let mut host = TestHost::default();
        let program = compile("def p():\n  while True:\n    x = 1\n  end\nend").unwrap();
        let mut interp = Interp::new(&program);
        assert_eq!(interp.step(&mut host), StepOutcome::Running);
        host.tick += 1;
        assert_eq!(interp.step(&mut host), StepOutcome::Running);
    }

    #[test]
    fn set_tcp_and_poses() {
        let mut host = TestHost::default();
        let src = "def p():\n  set_tcp(p[0, 0, 0.0848, 0, 0, 0])\n  x = get_actual_tcp_pose()\n  textmsg(x[2])\nend";
        assert_eq!(run(src, &mut host, 5), StepOutcome::Finished);
        assert_eq!(host.tcp[2], 0.0848);
        assert_eq!(host.messages, vec!["0.3"]);
    }
}
