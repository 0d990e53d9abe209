//! The stepped interpreter: the controller calls [`Interp::step`] once per tick; blocking
//! built-ins (movej, stopj, sleep, sync) suspend the program until their condition holds, so
//! a program runs on simulated time and never on a thread of its own.

use std::collections::HashMap;
use std::fmt;
use std::sync::Arc;

use super::builtins::{self, integer, number};
use super::parser::{Arg, BinOp, Block, Decl, Expr, ExprKind, Function, Program, Stmt, StmtKind};
use super::{Pos, ScriptError, ScriptErrorKind, ScriptHost};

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
    pub(crate) fn type_name(&self) -> &'static str {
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

/// What a suspended thread waits for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Wait {
    Motion,
    /// A move with a blend radius: until the next move may blend in.
    Blend,
    Until(f64),
    AfterTick(u64),
    /// `join`: until the thread with this handle has ended.
    Join(i64),
}

#[derive(Debug, Clone)]
struct Frame {
    block: Block,
    pc: usize,
    cond: Option<Arc<Expr>>,
}

/// Where a function's result goes when it returns.
#[derive(Debug, Clone)]
enum ReturnTo {
    /// A call statement: dropped.
    Discard,
    /// `name = f(…)`: assigned in the caller's scope.
    Assign(Decl, String),
    /// A call inside an expression, run to its end at once: kept for the caller.
    Nested,
}

/// One function call's variables.
#[derive(Debug, Clone)]
struct Scope {
    locals: HashMap<String, Value>,
    /// `frames.len()` below the function's body frame: the call returns when the frames
    /// shrink to this.
    base: usize,
    ret: ReturnTo,
}

/// A URScript thread: the program's main thread (handle 0) or one started by `run`.
#[derive(Debug, Clone, Default)]
struct Thread {
    id: i64,
    frames: Vec<Frame>,
    scopes: Vec<Scope>,
    wait: Option<Wait>,
    done: bool,
    /// The result of the last nested call.
    nested_result: Option<Value>,
}

enum Flow {
    Next,
    Wait(Wait),
    Halt,
}

/// What running a thread's next statement did.
enum Unit {
    Continue,
    Wait(Wait),
    Halt,
    /// The thread has no statement left.
    Done,
}

/// Threads alive at once at most (URScript programs start a handful).
const MAX_THREADS: usize = 64;

/// Statements a call inside an expression may run before it counts as a runaway.
const NESTED_BUDGET: usize = 100_000;

/// A running program: its main thread and the threads it started, stepped in order once per
/// controller tick (each until it waits), as a controller schedules URScript threads.
#[derive(Debug, Clone)]
pub struct Interp {
    name: String,
    secondary: bool,
    functions: Arc<HashMap<String, Arc<Function>>>,
    globals: HashMap<String, Value>,
    threads: Vec<Thread>,
    next_thread: i64,
    done: bool,
    line: u32,
}

/// Checks that every called name is a built-in or a function of the program, and every
/// `run` names a thread, before the program starts.
pub(crate) fn check_names(program: &Program) -> Result<(), ScriptError> {
    let functions = &program.functions;
    let not_found = |pos: Pos, name: &str| ScriptError {
        kind: ScriptErrorKind::NameNotFound,
        pos,
        message: name.to_string(),
    };
    let expr_check = |e: &Expr| -> Result<(), ScriptError> {
        let mut stack = vec![e];
        while let Some(e) = stack.pop() {
            match &e.kind {
                ExprKind::Call(name, args) => {
                    if builtins::find(name).is_none() && !functions.contains_key(name) {
                        return Err(not_found(e.pos, name));
                    }
                    stack.extend(args.iter().map(|a| &a.value));
                }
                ExprKind::Run(name) if !functions.get(name).is_some_and(|f| f.thread) => {
                    return Err(not_found(e.pos, name));
                }
                ExprKind::List(items) | ExprKind::Pose(items) => stack.extend(items.iter()),
                ExprKind::Neg(x) | ExprKind::Not(x) => stack.push(x),
                ExprKind::Binary(_, l, r) | ExprKind::Index(l, r) => {
                    stack.push(l);
                    stack.push(r);
                }
                _ => {}
            }
        }
        Ok(())
    };
    let mut blocks: Vec<&[Stmt]> = vec![&program.body];
    for f in functions.values() {
        blocks.push(&f.body);
        for (_, d) in &f.params {
            if let Some(d) = d {
                expr_check(d)?;
            }
        }
    }
    while let Some(stmts) = blocks.pop() {
        for s in stmts {
            match &s.kind {
                StmtKind::Assign { index, value, .. } => {
                    if let Some(i) = index {
                        expr_check(i)?;
                    }
                    expr_check(value)?;
                }
                StmtKind::Expr(e) | StmtKind::Kill(e) | StmtKind::Join(e) => expr_check(e)?,
                StmtKind::Return(Some(e)) => expr_check(e)?,
                StmtKind::If {
                    branches,
                    otherwise,
                } => {
                    for (c, body) in branches {
                        expr_check(c)?;
                        blocks.push(body);
                    }
                    if let Some(o) = otherwise {
                        blocks.push(o);
                    }
                }
                StmtKind::While { cond, body } => {
                    expr_check(cond)?;
                    blocks.push(body);
                }
                _ => {}
            }
        }
    }
    Ok(())
}

impl Interp {
    /// A program ready to run from its first statement.
    pub fn new(program: &Program) -> Interp {
        Interp {
            name: program.name.clone(),
            secondary: program.secondary,
            functions: program.functions.clone(),
            globals: HashMap::new(),
            threads: vec![Thread {
                id: 0,
                frames: vec![Frame {
                    block: program.body.clone(),
                    pc: 0,
                    cond: None,
                }],
                ..Thread::default()
            }],
            next_thread: 1,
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

    /// A global variable's value, for tests and the truth port.
    pub fn var(&self, name: &str) -> Option<&Value> {
        self.globals.get(name)
    }

    /// Threads started by `run` that are still alive.
    pub fn thread_count(&self) -> usize {
        self.threads.iter().filter(|t| t.id != 0 && !t.done).count()
    }

    /// Runs every thread until it waits, ends, fails or has used this tick's budget: the
    /// main thread first, then the others in the order they were started. The program ends
    /// with its main thread; an error in any thread ends it.
    pub fn step(&mut self, host: &mut dyn ScriptHost) -> StepOutcome {
        if self.done {
            return StepOutcome::Finished;
        }
        let mut i = 0;
        while i < self.threads.len() {
            if self.threads[i].done {
                i += 1;
                continue;
            }
            let id = self.threads[i].id;
            let mut th = std::mem::replace(
                &mut self.threads[i],
                Thread {
                    id,
                    ..Thread::default()
                },
            );
            let r = self.run_thread(&mut th, host);
            // `kill` of the running thread marks its placeholder.
            if self.threads[i].done {
                th.done = true;
            }
            self.threads[i] = th;
            match r {
                Err(e) => {
                    self.done = true;
                    return StepOutcome::Error(e);
                }
                Ok(true) => {
                    self.done = true;
                    return StepOutcome::Finished;
                }
                Ok(false) => {}
            }
            if i == 0 && self.threads[0].done {
                self.done = true;
                return StepOutcome::Finished;
            }
            i += 1;
        }
        self.threads.retain(|t| t.id == 0 || !t.done);
        StepOutcome::Running
    }

    /// Runs one thread for this tick; Ok(true) when it halted the program.
    fn run_thread(
        &mut self,
        th: &mut Thread,
        host: &mut dyn ScriptHost,
    ) -> Result<bool, ScriptError> {
        if let Some(w) = th.wait {
            let waiting = match w {
                Wait::Motion => host.is_moving(),
                Wait::Blend => !host.blend_ready(),
                Wait::Until(t) => host.now() < t - 1e-9,
                Wait::AfterTick(n) => host.tick() <= n,
                Wait::Join(id) => self.threads.iter().any(|t| t.id == id && !t.done),
            };
            if waiting {
                return Ok(false);
            }
            th.wait = None;
        }
        for _ in 0..BUDGET_PER_TICK {
            match self.unit(th, host)? {
                Unit::Continue => {}
                Unit::Wait(w) => {
                    th.wait = Some(w);
                    return Ok(false);
                }
                Unit::Halt => return Ok(true),
                Unit::Done => {
                    th.done = true;
                    return Ok(false);
                }
            }
        }
        Ok(false)
    }

    /// Runs the thread's next statement (or ends the block it is at the end of).
    fn unit(&mut self, th: &mut Thread, host: &mut dyn ScriptHost) -> Result<Unit, ScriptError> {
        let Some(frame) = th.frames.last_mut() else {
            return Ok(Unit::Done);
        };
        if frame.pc >= frame.block.len() {
            if let Some(cond) = frame.cond.clone() {
                if self.condition(th, &cond, host)? {
                    if let Some(f) = th.frames.last_mut() {
                        f.pc = 0;
                    }
                    return Ok(Unit::Continue);
                }
            }
            th.frames.pop();
            if th.scopes.last().is_some_and(|s| s.base == th.frames.len()) {
                self.finish_call(th, Value::None)?;
            }
            return Ok(Unit::Continue);
        }
        let block = frame.block.clone();
        frame.pc += 1;
        let stmt = &block[frame.pc - 1];
        self.line = stmt.pos.line;
        Ok(match self.exec(th, stmt, host)? {
            Flow::Next => Unit::Continue,
            Flow::Wait(w) => Unit::Wait(w),
            Flow::Halt => Unit::Halt,
        })
    }

    /// Ends the innermost call with `value`.
    fn finish_call(&mut self, th: &mut Thread, value: Value) -> Result<(), ScriptError> {
        let Some(scope) = th.scopes.pop() else {
            return Ok(());
        };
        th.frames.truncate(scope.base);
        match scope.ret {
            ReturnTo::Discard => {}
            ReturnTo::Assign(decl, name) => self.assign(th, decl, &name, value),
            ReturnTo::Nested => th.nested_result = Some(value),
        }
        Ok(())
    }

    fn lookup<'a>(&'a self, th: &'a Thread, name: &str) -> Option<&'a Value> {
        th.scopes
            .last()
            .and_then(|s| s.locals.get(name))
            .or_else(|| self.globals.get(name))
    }

    fn lookup_mut<'a>(&'a mut self, th: &'a mut Thread, name: &str) -> Option<&'a mut Value> {
        if let Some(v) = th.scopes.last_mut().and_then(|s| s.locals.get_mut(name)) {
            return Some(v);
        }
        self.globals.get_mut(name)
    }

    /// URScript's scoping: at the program's top level every variable is global; in a
    /// function or thread a plain assignment reaches a local of that name, else a global of
    /// that name, else makes a local.
    fn assign(&mut self, th: &mut Thread, decl: Decl, name: &str, value: Value) {
        let Some(scope) = th.scopes.last_mut() else {
            self.globals.insert(name.to_string(), value);
            return;
        };
        let global = match decl {
            Decl::Global => true,
            Decl::Local => false,
            Decl::Plain => !scope.locals.contains_key(name) && self.globals.contains_key(name),
        };
        if global {
            self.globals.insert(name.to_string(), value);
        } else {
            scope.locals.insert(name.to_string(), value);
        }
    }

    fn condition(
        &mut self,
        th: &mut Thread,
        cond: &Expr,
        host: &mut dyn ScriptHost,
    ) -> Result<bool, ScriptError> {
        match self.eval(th, cond, host)? {
            Value::Bool(b) => Ok(b),
            other => Err(ScriptError::type_error(
                cond.pos,
                format!("condition is {}, not bool", other.type_name()),
            )),
        }
    }

    fn push(
        th: &mut Thread,
        block: Block,
        cond: Option<Arc<Expr>>,
        pos: Pos,
    ) -> Result<(), ScriptError> {
        if th.frames.len() >= MAX_DEPTH {
            return Err(ScriptError::runtime(pos, "blocks nested too deep".into()));
        }
        th.frames.push(Frame { block, pc: 0, cond });
        Ok(())
    }

    /// Binds a user function's arguments and pushes its body.
    fn enter(
        &mut self,
        th: &mut Thread,
        f: &Arc<Function>,
        args: &[Arg],
        pos: Pos,
        ret: ReturnTo,
        host: &mut dyn ScriptHost,
    ) -> Result<(), ScriptError> {
        if f.thread {
            return Err(ScriptError::runtime(
                pos,
                format!("{} is a thread: start it with run", f.name),
            ));
        }
        if th.scopes.len() >= MAX_DEPTH {
            return Err(ScriptError::runtime(pos, "calls nested too deep".into()));
        }
        let mut bound: Vec<Option<Value>> = vec![None; f.params.len()];
        let mut positional = 0;
        for arg in args {
            let slot = match &arg.name {
                None => {
                    positional += 1;
                    positional - 1
                }
                Some(n) => f.params.iter().position(|(p, _)| p == n).ok_or_else(|| {
                    ScriptError::runtime(arg.value.pos, format!("{} has no argument {n}", f.name))
                })?,
            };
            if slot >= f.params.len() {
                return Err(ScriptError::runtime(
                    arg.value.pos,
                    format!("{} takes {} arguments", f.name, f.params.len()),
                ));
            }
            bound[slot] = Some(self.eval(th, &arg.value, host)?);
        }
        let mut locals = HashMap::new();
        for ((pname, default), v) in f.params.iter().zip(bound) {
            let v = match (v, default) {
                (Some(v), _) => v,
                (None, Some(d)) => self.eval(th, d, host)?,
                (None, None) => {
                    return Err(ScriptError::runtime(
                        pos,
                        format!("{}: missing argument {pname}", f.name),
                    ))
                }
            };
            locals.insert(pname.clone(), v);
        }
        th.scopes.push(Scope {
            locals,
            base: th.frames.len(),
            ret,
        });
        Self::push(th, f.body.clone(), None, pos)
    }

    /// Runs a user function called inside an expression to its end at once; it may not wait.
    fn call_nested(
        &mut self,
        th: &mut Thread,
        f: &Arc<Function>,
        args: &[Arg],
        pos: Pos,
        host: &mut dyn ScriptHost,
    ) -> Result<Value, ScriptError> {
        let depth = th.scopes.len();
        self.enter(th, f, args, pos, ReturnTo::Nested, host)?;
        for _ in 0..NESTED_BUDGET {
            if th.scopes.len() <= depth {
                return Ok(th.nested_result.take().unwrap_or(Value::None));
            }
            match self.unit(th, host)? {
                Unit::Continue => {}
                Unit::Wait(_) => {
                    return Err(ScriptError::runtime(
                        pos,
                        format!(
                            "{} waits (a motion, sleep or sync) inside an expression; the mock \
                             runs such functions only as a statement or as `x = {}(…)`",
                            f.name, f.name
                        ),
                    ))
                }
                Unit::Halt => {
                    return Err(ScriptError::runtime(
                        pos,
                        format!("halt inside {}, called in an expression", f.name),
                    ))
                }
                Unit::Done => break,
            }
        }
        if th.scopes.len() <= depth {
            return Ok(th.nested_result.take().unwrap_or(Value::None));
        }
        Err(ScriptError::runtime(
            pos,
            format!(
                "{} ran {NESTED_BUDGET} statements without returning",
                f.name
            ),
        ))
    }

    fn exec(
        &mut self,
        th: &mut Thread,
        stmt: &Stmt,
        host: &mut dyn ScriptHost,
    ) -> Result<Flow, ScriptError> {
        match &stmt.kind {
            StmtKind::Assign {
                decl,
                name,
                index,
                value,
            } => {
                if index.is_none() {
                    if let ExprKind::Call(fname, args) = &value.kind {
                        if let Some(f) = self.functions.get(fname).cloned() {
                            let ret = ReturnTo::Assign(*decl, name.clone());
                            self.enter(th, &f, args, value.pos, ret, host)?;
                            return Ok(Flow::Next);
                        }
                    }
                }
                let v = self.eval(th, value, host)?;
                match index {
                    None => self.assign(th, *decl, name, v),
                    Some(ix) => {
                        let i = self.eval(th, ix, host)?;
                        let Some(target) = self.lookup_mut(th, name) else {
                            return Err(name_not_found(stmt.pos, name));
                        };
                        set_element(target, &i, v, ix.pos)?;
                    }
                }
                Ok(Flow::Next)
            }
            StmtKind::Expr(e) => match &e.kind {
                ExprKind::Call(name, args) => {
                    if let Some(f) = self.functions.get(name).cloned() {
                        self.enter(th, &f, args, e.pos, ReturnTo::Discard, host)?;
                        return Ok(Flow::Next);
                    }
                    let (_, wait) = self.call(th, name, args, e.pos, true, host)?;
                    Ok(wait.map_or(Flow::Next, Flow::Wait))
                }
                _ => {
                    self.eval(th, e, host)?;
                    Ok(Flow::Next)
                }
            },
            StmtKind::If {
                branches,
                otherwise,
            } => {
                for (cond, body) in branches {
                    if self.condition(th, cond, host)? {
                        Self::push(th, body.clone(), None, stmt.pos)?;
                        return Ok(Flow::Next);
                    }
                }
                if let Some(body) = otherwise {
                    Self::push(th, body.clone(), None, stmt.pos)?;
                }
                Ok(Flow::Next)
            }
            StmtKind::While { cond, body } => {
                if self.condition(th, cond, host)? {
                    Self::push(th, body.clone(), Some(cond.clone()), stmt.pos)?;
                }
                Ok(Flow::Next)
            }
            StmtKind::Break | StmtKind::Continue => {
                let is_break = matches!(stmt.kind, StmtKind::Break);
                // A loop of this call: frames above the function's body frame (or the
                // program's first frame).
                let floor = th.scopes.last().map_or(0, |s| s.base) + 1;
                while th.frames.len() >= floor {
                    let Some(top) = th.frames.last_mut() else {
                        break;
                    };
                    if top.cond.is_some() {
                        if is_break {
                            th.frames.pop();
                        } else {
                            top.pc = top.block.len();
                        }
                        return Ok(Flow::Next);
                    }
                    if th.frames.len() == floor {
                        break;
                    }
                    th.frames.pop();
                }
                Err(ScriptError::syntax(
                    stmt.pos,
                    format!(
                        "{} outside a loop",
                        if is_break { "break" } else { "continue" }
                    ),
                ))
            }
            StmtKind::Return(value) => {
                let v = match value {
                    Some(e) => self.eval(th, e, host)?,
                    None => Value::None,
                };
                if th.scopes.is_empty() {
                    // `return` at the program's top level ends the thread.
                    th.frames.clear();
                    return Ok(Flow::Next);
                }
                self.finish_call(th, v)?;
                Ok(Flow::Next)
            }
            StmtKind::Kill(e) => {
                let id = match self.eval(th, e, host)? {
                    Value::Int(id) => id,
                    other => {
                        return Err(ScriptError::type_error(
                            e.pos,
                            format!("kill needs a thread handle, not {}", other.type_name()),
                        ))
                    }
                };
                // Handle 0 is no thread (a handle variable before its `run`).
                if id == 0 {
                    return Ok(Flow::Next);
                }
                if id == th.id {
                    th.done = true;
                    th.frames.clear();
                    return Ok(Flow::Wait(Wait::AfterTick(host.tick())));
                }
                if let Some(t) = self.threads.iter_mut().find(|t| t.id == id) {
                    t.done = true;
                }
                Ok(Flow::Next)
            }
            StmtKind::Join(e) => match self.eval(th, e, host)? {
                Value::Int(id) => Ok(Flow::Wait(Wait::Join(id))),
                other => Err(ScriptError::type_error(
                    e.pos,
                    format!("join needs a thread handle, not {}", other.type_name()),
                )),
            },
            // A thread runs until it waits, so no other thread runs inside a section that
            // does not wait: the section is atomic without a lock.
            StmtKind::Critical(_) => Ok(Flow::Next),
            StmtKind::Halt => Ok(Flow::Halt),
            StmtKind::Pass => Ok(Flow::Next),
        }
    }

    fn eval(
        &mut self,
        th: &mut Thread,
        e: &Expr,
        host: &mut dyn ScriptHost,
    ) -> Result<Value, ScriptError> {
        Ok(match &e.kind {
            ExprKind::Int(v) => Value::Int(*v),
            ExprKind::Float(v) => Value::Float(*v),
            ExprKind::Bool(v) => Value::Bool(*v),
            ExprKind::Str(s) => Value::Str(s.clone()),
            ExprKind::List(items) => {
                let mut out = Vec::with_capacity(items.len());
                for item in items {
                    out.push(self.eval(th, item, host)?);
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
                    let v = self.eval(th, item, host)?;
                    *slot = number(&v, item.pos)?;
                }
                Value::Pose(p)
            }
            ExprKind::Var(name) => match self.lookup(th, name) {
                Some(v) => v.clone(),
                None => return Err(name_not_found(e.pos, name)),
            },
            ExprKind::Neg(x) => match self.eval(th, x, host)? {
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
            ExprKind::Not(x) => match self.eval(th, x, host)? {
                Value::Bool(v) => Value::Bool(!v),
                other => {
                    return Err(ScriptError::type_error(
                        e.pos,
                        format!("not of {}", other.type_name()),
                    ))
                }
            },
            ExprKind::Binary(op, l, r) => {
                let lv = self.eval(th, l, host)?;
                // and/or short-circuit, as in URScript.
                match (op, &lv) {
                    (BinOp::And, Value::Bool(false)) => return Ok(Value::Bool(false)),
                    (BinOp::Or, Value::Bool(true)) => return Ok(Value::Bool(true)),
                    _ => {}
                }
                let rv = self.eval(th, r, host)?;
                binary(*op, lv, rv, e.pos)?
            }
            ExprKind::Index(base, ix) => {
                let bv = self.eval(th, base, host)?;
                let iv = self.eval(th, ix, host)?;
                get_element(&bv, &iv, ix.pos)?
            }
            ExprKind::Call(name, args) => {
                if let Some(f) = self.functions.get(name).cloned() {
                    return self.call_nested(th, &f, args, e.pos, host);
                }
                self.call(th, name, args, e.pos, false, host)?.0
            }
            ExprKind::Run(name) => {
                let Some(f) = self.functions.get(name).filter(|f| f.thread).cloned() else {
                    return Err(name_not_found(e.pos, name));
                };
                if self.threads.iter().filter(|t| !t.done).count() >= MAX_THREADS {
                    return Err(ScriptError::runtime(
                        e.pos,
                        format!("more than {MAX_THREADS} threads"),
                    ));
                }
                let id = self.next_thread;
                self.next_thread += 1;
                self.threads.push(Thread {
                    id,
                    frames: vec![Frame {
                        block: f.body.clone(),
                        pc: 0,
                        cond: None,
                    }],
                    scopes: vec![Scope {
                        locals: HashMap::new(),
                        base: 0,
                        ret: ReturnTo::Discard,
                    }],
                    ..Thread::default()
                });
                Value::Int(id)
            }
        })
    }

    /// Calls a built-in. In an expression (`statement == false`) a blocking built-in is a
    /// type error, because it returns no value.
    fn call(
        &mut self,
        th: &mut Thread,
        name: &str,
        args: &[Arg],
        pos: Pos,
        statement: bool,
        host: &mut dyn ScriptHost,
    ) -> Result<(Value, Option<Wait>), ScriptError> {
        let Some(def) = builtins::find(name) else {
            return Err(name_not_found(pos, name));
        };
        if def.unsupported {
            return Err(builtins::unsupported(name, pos));
        }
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
            let v = self.eval(th, &arg.value, host)?;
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
        builtins::call(def, &values, pos, host)
    }
}

fn name_not_found(pos: Pos, name: &str) -> ScriptError {
    ScriptError {
        kind: ScriptErrorKind::NameNotFound,
        pos,
        message: name.to_string(),
    }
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
    use super::super::{compile, RegisterKind};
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

    #[test]
    fn functions_return_values_and_scope_as_urscript() {
        let mut host = TestHost::default();
        let src = "def p():\n  global counter = 0\n  def bump(by=1):\n    counter = counter + by\n    local tmp = counter * 2\n    return tmp\n  end\n  def scale(p, k):\n    p[0] = p[0] * k\n    return p\n  end\n  x = bump()\n  y = bump(by=3) + 1\n  q = scale(p[1, 2, 3, 0, 0, 0], 2)\n  textmsg(x, y)\n  textmsg(counter)\n  textmsg(q[0])\nend\n";
        assert_eq!(run(src, &mut host, 10), StepOutcome::Finished);
        assert_eq!(host.messages, vec!["29", "4", "2.0"]);
    }

    #[test]
    fn a_value_may_follow_its_equals_sign_on_the_next_line() {
        // What ur_rtde's register offset injection produces.
        let mut host = TestHost::default();
        let src = "def p():\n  global a = # float register offset\n0  global b = # int\n24  global c = 2\n  textmsg(a + b + c)\nend\n";
        assert_eq!(run(src, &mut host, 5), StepOutcome::Finished);
        assert_eq!(host.messages, vec!["26"]);
    }

    #[test]
    fn threads_run_one_step_per_tick_and_die_when_killed() {
        let mut host = TestHost::default();
        let src = "def p():\n  global n = 0\n  thread counter():\n    while True:\n      n = n + 1\n      sync()\n    end\n  end\n  t = run counter()\n  sleep(0.01)\n  kill t\n  seen = n\n  sleep(0.01)\n  textmsg(seen, n)\nend\n";
        let program = compile(src).unwrap();
        let mut interp = Interp::new(&program);
        let mut ticks = 0;
        loop {
            match interp.step(&mut host) {
                StepOutcome::Running => {
                    host.tick += 1;
                    ticks += 1;
                    assert!(ticks < 100);
                    if ticks == 2 {
                        assert_eq!(interp.thread_count(), 1);
                    }
                }
                StepOutcome::Finished => break,
                StepOutcome::Error(e) => panic!("{e}"),
            }
        }
        // One increment per tick in ticks 0–4 (the main thread sleeps 5 ticks and runs
        // first in tick 5), none after the kill.
        assert_eq!(host.messages, vec!["55"]);
        assert_eq!(interp.thread_count(), 0);
    }

    #[test]
    fn a_function_that_waits_inside_an_expression_is_an_error_with_its_position() {
        let mut host = TestHost::default();
        let src =
            "def p():\n  def slow():\n    sleep(0.1)\n    return 1\n  end\n  x = 1 + slow()\nend\n";
        let StepOutcome::Error(e) = run(src, &mut host, 5) else {
            panic!("no error")
        };
        assert_eq!(e.pos, Pos { line: 6, col: 11 });
        // As a statement's whole value it waits as a controller does.
        let src = "def p():\n  def slow():\n    sleep(0.01)\n    return 7\n  end\n  x = slow()\n  textmsg(x)\nend\n";
        assert_eq!(run(src, &mut host, 20), StepOutcome::Finished);
        assert_eq!(host.messages, vec!["7"]);
    }

    #[test]
    fn unsupported_functions_compile_and_fail_where_they_are_called() {
        let mut host = TestHost::default();
        let src = "def p():\n  textmsg(\"a\")\n  force_mode(p[0,0,0,0,0,0], [0,0,1,0,0,0], [0,0,5,0,0,0], 2, [1,1,1,1,1,1])\nend\n";
        let StepOutcome::Error(e) = run(src, &mut host, 5) else {
            panic!("no error")
        };
        assert_eq!(e.kind, ScriptErrorKind::Runtime);
        assert_eq!(e.pos, Pos { line: 3, col: 3 });
        assert!(
            e.message.contains("force_mode is not supported"),
            "{}",
            e.message
        );
        assert_eq!(host.messages, vec!["a"]);
    }

    #[test]
    fn pose_arithmetic() {
        let mut host = TestHost::default();
        let src = "def p():\n  a = p[0.1, 0, 0, 0, 0, 1.5707963267948966]\n  b = pose_trans(a, p[0.2, 0, 0, 0, 0, 0])\n  c = pose_trans(a, pose_inv(a))\n  textmsg(norm([b[0] - 0.1, b[1] - 0.2, b[2]]) < 1e-12)\n  textmsg(norm(c) < 1e-12)\n  d = pose_add(p[1, 2, 3, 0, 0, 0], p[1, 1, 1, 0, 0, 0])\n  textmsg(d[2])\nend\n";
        assert_eq!(run(src, &mut host, 5), StepOutcome::Finished);
        assert_eq!(host.messages, vec!["True", "True", "4.0"]);
    }

    #[test]
    fn runaway_recursion_is_an_error_not_a_stack_overflow() {
        let mut host = TestHost::default();
        for src in [
            "def p():\n  def f(n):\n    return f(n + 1) + 1\n  end\n  x = f(0)\nend\n",
            "def p():\n  def f(n):\n    f(n + 1)\n  end\n  f(0)\nend\n",
        ] {
            let StepOutcome::Error(e) = run(src, &mut host, 50) else {
                panic!("no error for {src}")
            };
            assert!(e.message.contains("too deep"), "{}", e.message);
        }
    }
}
