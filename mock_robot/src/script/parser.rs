//! A recursive-descent parser for the mock's URScript subset.
//!
//! # Grammar
//! ```text
//! script   := NL* (("def" | "sec") NAME "(" ")" ":" NL block "end" NL* | block) EOF
//! block    := (stmt (NL | before "global"/"local"))*
//! stmt     := "if" expr ":" NL block ("elif" expr ":" NL block)* ["else" ":" NL block] "end"
//!           | "while" expr ":" NL block "end"
//!           | "def" NAME "(" [param ("," param)*] ")" ":" NL block "end"
//!           | "thread" NAME "(" ")" ":" NL block "end"
//!           | "return" [expr] | "kill" expr | "join" expr
//!           | "enter_critical" | "exit_critical"
//!           | "break" | "continue" | "halt" | "pass"
//!           | ["global" | "local"] NAME ["[" expr "]"] "=" NL* expr
//!           | expr
//! param    := NAME ["=" expr]
//! expr     := or;  or := and ("or" and)*;  and := not ("and" not)*;  not := "not" not | cmp
//! cmp      := sum [("==" | "!=" | "<" | "<=" | ">" | ">=") sum]
//! sum      := term (("+" | "-") term)*;  term := unary (("*" | "/" | "%") unary)*
//! unary    := "-" unary | postfix;  postfix := atom ("[" expr "]")*
//! atom     := INT | FLOAT | STRING | "True" | "False" | "[" list "]" | "p[" list "]"
//!           | NAME "(" args ")" | NAME | "(" expr ")" | "run" NAME "(" ")"
//! args     := [arg ("," arg)*];  arg := [NAME "="] expr
//! ```
//!
//! Functions and threads are defined anywhere in the program and hoisted into one table, as
//! a controller compiles them. A value may follow its `=` on the next line, and a `global` or
//! `local` assignment may follow a statement on the same line: what ur_rtde's register
//! offset injection (`= # float register offset` then `0` on the next line) produces. Inside
//! a function with a parameter named `p`, `p[i]` indexes it (ur_rtde's `scale_pose(p, …)`).

use std::collections::HashMap;
use std::sync::Arc;

use super::lexer::{tokenize, Tok, Token};
use super::{Pos, ScriptError};

/// A binary operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BinOp {
    /// `+`
    Add,
    /// `-`
    Sub,
    /// `*`
    Mul,
    /// `/`
    Div,
    /// `%`
    Rem,
    /// `==`
    Eq,
    /// `!=`
    Ne,
    /// `<`
    Lt,
    /// `<=`
    Le,
    /// `>`
    Gt,
    /// `>=`
    Ge,
    /// `and`
    And,
    /// `or`
    Or,
}

/// An expression and where it starts.
#[derive(Debug, Clone, PartialEq)]
pub struct Expr {
    /// What it is.
    pub kind: ExprKind,
    /// Where it starts.
    pub pos: Pos,
}

/// The kinds of expression.
#[derive(Debug, Clone, PartialEq)]
pub enum ExprKind {
    /// Integer literal.
    Int(i64),
    /// Float literal.
    Float(f64),
    /// Boolean literal.
    Bool(bool),
    /// String literal.
    Str(String),
    /// `[a, b, …]`
    List(Vec<Expr>),
    /// `p[x, y, z, rx, ry, rz]`
    Pose(Vec<Expr>),
    /// A variable.
    Var(String),
    /// `-x`
    Neg(Box<Expr>),
    /// `not x`
    Not(Box<Expr>),
    /// `a op b`
    Binary(BinOp, Box<Expr>, Box<Expr>),
    /// `x[i]`
    Index(Box<Expr>, Box<Expr>),
    /// `name(args)`
    Call(String, Vec<Arg>),
    /// `run name()`: starts a thread, yields its handle.
    Run(String),
}

/// A call argument, positional or named.
#[derive(Debug, Clone, PartialEq)]
pub struct Arg {
    /// The name of a named argument (`a=1.2`).
    pub name: Option<String>,
    /// Its value.
    pub value: Expr,
}

/// A block of statements, shared by the program and the interpreter's frames.
pub type Block = Arc<[Stmt]>;

/// A statement and where it starts.
#[derive(Debug, Clone, PartialEq)]
pub struct Stmt {
    /// What it is.
    pub kind: StmtKind,
    /// Where it starts.
    pub pos: Pos,
}

/// The kinds of statement.
#[derive(Debug, Clone, PartialEq)]
pub enum StmtKind {
    /// `name = expr` or `name[index] = expr`.
    Assign {
        /// How the variable is declared.
        decl: Decl,
        /// The variable.
        name: String,
        /// The element index, for `name[i] = …`.
        index: Option<Expr>,
        /// The value.
        value: Expr,
    },
    /// An expression evaluated for its effect (a call).
    Expr(Expr),
    /// `if … elif … else … end`.
    If {
        /// Conditions and their blocks, in order.
        branches: Vec<(Expr, Block)>,
        /// The else block.
        otherwise: Option<Block>,
    },
    /// `while cond: … end`.
    While {
        /// The condition.
        cond: Arc<Expr>,
        /// The body.
        body: Block,
    },
    /// `break`
    Break,
    /// `continue`
    Continue,
    /// `halt`: ends the program.
    Halt,
    /// `pass`
    Pass,
    /// `return [value]`.
    Return(Option<Expr>),
    /// `kill handle`: stops a thread.
    Kill(Expr),
    /// `join handle`: waits for a thread to end.
    Join(Expr),
    /// `enter_critical` (true) / `exit_critical` (false).
    Critical(bool),
}

/// How an assignment names its variable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decl {
    /// `x = …`: the local if there is one, else the global if there is one, else a new
    /// local (a new global at the program's top level).
    Plain,
    /// `global x = …`
    Global,
    /// `local x = …`
    Local,
}

/// A function (`def`) or thread (`thread`) of a program.
#[derive(Debug, Clone, PartialEq)]
pub struct Function {
    /// Its name.
    pub name: String,
    /// Parameters and their default values.
    pub params: Vec<(String, Option<Expr>)>,
    /// The body.
    pub body: Block,
    /// Whether it is a thread (started with `run`).
    pub thread: bool,
    /// Where it is defined.
    pub pos: Pos,
}

/// A parsed program.
#[derive(Debug, Clone, PartialEq)]
pub struct Program {
    /// Its name (`def name():`), or "script" for bare statements.
    pub name: String,
    /// Whether it is a `sec` (secondary) program.
    pub secondary: bool,
    /// The body.
    pub body: Block,
    /// Functions and threads defined in it, by name.
    pub functions: Arc<HashMap<String, Arc<Function>>>,
}

/// Parses a script into a program.
pub fn parse(src: &str) -> Result<Program, ScriptError> {
    let tokens = tokenize(src)?;
    let mut p = Parser {
        tokens,
        at: 0,
        depth: 0,
        functions: HashMap::new(),
        params: Vec::new(),
    };
    p.skip_newlines();
    let program = if let Tok::Kw(kw @ ("def" | "sec")) = p.peek().tok {
        p.bump();
        let name = p.ident()?;
        p.expect_op("(")?;
        p.expect_op(")")?;
        p.expect_op(":")?;
        p.expect_newline()?;
        let body = p.block(&["end"])?;
        p.expect_kw("end")?;
        p.skip_newlines();
        Program {
            name,
            secondary: kw == "sec",
            body,
            functions: Arc::new(std::mem::take(&mut p.functions)),
        }
    } else {
        let body = p.block(&[])?;
        Program {
            name: "script".into(),
            secondary: false,
            body,
            functions: Arc::new(std::mem::take(&mut p.functions)),
        }
    };
    match p.peek().tok {
        Tok::Eof => Ok(program),
        _ => Err(p.unexpected()),
    }
}

/// Expression and block nesting at most, so no script can overflow the parser's stack.
pub const MAX_NESTING: usize = 64;

struct Parser {
    tokens: Vec<Token>,
    at: usize,
    depth: usize,
    functions: HashMap<String, Arc<Function>>,
    /// Parameter names of the function being parsed.
    params: Vec<String>,
}

impl Parser {
    fn peek(&self) -> &Token {
        &self.tokens[self.at.min(self.tokens.len() - 1)]
    }

    fn peek2(&self) -> &Token {
        &self.tokens[(self.at + 1).min(self.tokens.len() - 1)]
    }

    fn bump(&mut self) -> Token {
        let t = self.peek().clone();
        if self.at < self.tokens.len() - 1 {
            self.at += 1;
        }
        t
    }

    fn unexpected(&self) -> ScriptError {
        let t = self.peek();
        let what = match &t.tok {
            Tok::Int(v) => v.to_string(),
            Tok::Float(v) => v.to_string(),
            Tok::Str(s) => format!("\"{s}\""),
            Tok::Ident(s) => s.clone(),
            Tok::Kw(k) => (*k).to_string(),
            Tok::PoseOpen => "p[".into(),
            Tok::Op(o) => (*o).to_string(),
            Tok::Newline => "end of line".into(),
            Tok::Eof => "end of script".into(),
        };
        ScriptError::syntax(t.pos, format!("unexpected {what}"))
    }

    fn skip_newlines(&mut self) {
        while self.peek().tok == Tok::Newline {
            self.bump();
        }
    }

    fn is_op(&self, op: &str) -> bool {
        matches!(self.peek().tok, Tok::Op(o) if o == op)
    }

    fn is_kw(&self, kw: &str) -> bool {
        matches!(self.peek().tok, Tok::Kw(k) if k == kw)
    }

    fn expect_op(&mut self, op: &str) -> Result<(), ScriptError> {
        if self.is_op(op) {
            self.bump();
            Ok(())
        } else {
            Err(self.unexpected())
        }
    }

    fn expect_kw(&mut self, kw: &str) -> Result<(), ScriptError> {
        if self.is_kw(kw) {
            self.bump();
            Ok(())
        } else {
            Err(self.unexpected())
        }
    }

    fn expect_newline(&mut self) -> Result<(), ScriptError> {
        match self.peek().tok {
            Tok::Newline => {
                self.skip_newlines();
                Ok(())
            }
            Tok::Eof => Ok(()),
            _ => Err(self.unexpected()),
        }
    }

    fn ident(&mut self) -> Result<String, ScriptError> {
        match &self.peek().tok {
            Tok::Ident(s) => {
                let s = s.clone();
                self.bump();
                Ok(s)
            }
            _ => Err(self.unexpected()),
        }
    }

    /// Statements up to (not including) one of the `terminators` keywords, or the end.
    fn block(&mut self, terminators: &[&str]) -> Result<Block, ScriptError> {
        let mut stmts = Vec::new();
        loop {
            self.skip_newlines();
            match self.peek().tok {
                Tok::Eof => break,
                Tok::Kw(k) if terminators.contains(&k) => break,
                _ => {}
            }
            if let Some(stmt) = self.stmt()? {
                stmts.push(stmt);
            }
            if !(self.is_kw("global") || self.is_kw("local")) {
                self.expect_newline()?;
            }
        }
        Ok(stmts.into())
    }

    /// A statement, or None for a definition (hoisted into the function table).
    fn stmt(&mut self) -> Result<Option<Stmt>, ScriptError> {
        if self.is_kw("def") || self.is_kw("thread") {
            self.nested(Self::definition)?;
            return Ok(None);
        }
        self.nested(Self::stmt_inner).map(Some)
    }

    fn definition(&mut self) -> Result<(), ScriptError> {
        let pos = self.peek().pos;
        let thread = self.is_kw("thread");
        self.bump();
        let name = self.ident()?;
        self.expect_op("(")?;
        let mut params: Vec<(String, Option<Expr>)> = Vec::new();
        if !self.is_op(")") {
            loop {
                let pname = self.ident()?;
                let default = if self.is_op("=") {
                    self.bump();
                    Some(self.expr()?)
                } else {
                    None
                };
                params.push((pname, default));
                if self.is_op(",") {
                    self.bump();
                } else {
                    break;
                }
            }
        }
        self.expect_op(")")?;
        if thread && !params.is_empty() {
            return Err(ScriptError::syntax(
                pos,
                "a thread takes no parameters".into(),
            ));
        }
        self.expect_op(":")?;
        self.expect_newline()?;
        let outer = std::mem::replace(
            &mut self.params,
            params.iter().map(|(n, _)| n.clone()).collect(),
        );
        let body = self.block(&["end"]);
        self.params = outer;
        let body = body?;
        self.expect_kw("end")?;
        if self.functions.contains_key(&name) {
            return Err(ScriptError::syntax(pos, format!("{name} is defined twice")));
        }
        self.functions.insert(
            name.clone(),
            Arc::new(Function {
                name,
                params,
                body,
                thread,
                pos,
            }),
        );
        Ok(())
    }

    /// The value of an assignment, which may begin on the next line.
    fn assigned_value(&mut self) -> Result<Expr, ScriptError> {
        self.skip_newlines();
        self.expr()
    }

    fn stmt_inner(&mut self) -> Result<Stmt, ScriptError> {
        let pos = self.peek().pos;
        let kind = match self.peek().tok.clone() {
            Tok::Kw("return") => {
                self.bump();
                if matches!(self.peek().tok, Tok::Newline | Tok::Eof) || self.is_kw("end") {
                    StmtKind::Return(None)
                } else {
                    StmtKind::Return(Some(self.expr()?))
                }
            }
            Tok::Kw("kill") => {
                self.bump();
                StmtKind::Kill(self.expr()?)
            }
            Tok::Kw("join") => {
                self.bump();
                StmtKind::Join(self.expr()?)
            }
            Tok::Kw("enter_critical") => {
                self.bump();
                StmtKind::Critical(true)
            }
            Tok::Kw("exit_critical") => {
                self.bump();
                StmtKind::Critical(false)
            }
            Tok::Kw("if") => {
                self.bump();
                let mut branches = Vec::new();
                let cond = self.expr()?;
                self.expect_op(":")?;
                self.expect_newline()?;
                let body = self.block(&["elif", "else", "end"])?;
                branches.push((cond, body));
                let mut otherwise = None;
                loop {
                    if self.is_kw("elif") {
                        self.bump();
                        let cond = self.expr()?;
                        self.expect_op(":")?;
                        self.expect_newline()?;
                        let body = self.block(&["elif", "else", "end"])?;
                        branches.push((cond, body));
                    } else if self.is_kw("else") {
                        self.bump();
                        self.expect_op(":")?;
                        self.expect_newline()?;
                        otherwise = Some(self.block(&["end"])?);
                        self.expect_kw("end")?;
                        break;
                    } else {
                        self.expect_kw("end")?;
                        break;
                    }
                }
                StmtKind::If {
                    branches,
                    otherwise,
                }
            }
            Tok::Kw("while") => {
                self.bump();
                let cond = self.expr()?;
                self.expect_op(":")?;
                self.expect_newline()?;
                let body = self.block(&["end"])?;
                self.expect_kw("end")?;
                StmtKind::While {
                    cond: Arc::new(cond),
                    body,
                }
            }
            Tok::Kw("break") => {
                self.bump();
                StmtKind::Break
            }
            Tok::Kw("continue") => {
                self.bump();
                StmtKind::Continue
            }
            Tok::Kw("halt") => {
                self.bump();
                StmtKind::Halt
            }
            Tok::Kw("pass") => {
                self.bump();
                StmtKind::Pass
            }
            Tok::Kw(kw @ ("global" | "local")) => {
                self.bump();
                let name = self.ident()?;
                self.expect_op("=")?;
                let value = self.assigned_value()?;
                StmtKind::Assign {
                    decl: if kw == "global" {
                        Decl::Global
                    } else {
                        Decl::Local
                    },
                    name,
                    index: None,
                    value,
                }
            }
            Tok::Ident(name) if matches!(self.peek2().tok, Tok::Op("=")) => {
                self.bump();
                self.bump();
                let value = self.assigned_value()?;
                StmtKind::Assign {
                    decl: Decl::Plain,
                    name,
                    index: None,
                    value,
                }
            }
            _ => {
                let e = self.expr()?;
                if self.is_op("=") {
                    // `name[i] = value`
                    if let ExprKind::Index(base, index) = e.kind {
                        if let ExprKind::Var(name) = base.kind {
                            self.bump();
                            let value = self.assigned_value()?;
                            return Ok(Stmt {
                                kind: StmtKind::Assign {
                                    decl: Decl::Plain,
                                    name,
                                    index: Some(*index),
                                    value,
                                },
                                pos,
                            });
                        }
                    }
                    return Err(ScriptError::syntax(pos, "cannot assign to this".into()));
                }
                StmtKind::Expr(e)
            }
        };
        Ok(Stmt { kind, pos })
    }

    fn expr(&mut self) -> Result<Expr, ScriptError> {
        self.nested(Self::or)
    }

    /// Runs `f` one nesting level deeper, refusing scripts nested beyond [`MAX_NESTING`].
    fn nested<T>(
        &mut self,
        f: impl FnOnce(&mut Self) -> Result<T, ScriptError>,
    ) -> Result<T, ScriptError> {
        if self.depth >= MAX_NESTING {
            return Err(ScriptError::syntax(
                self.peek().pos,
                format!("nested deeper than {MAX_NESTING} levels"),
            ));
        }
        self.depth += 1;
        let r = f(self);
        self.depth -= 1;
        r
    }

    fn or(&mut self) -> Result<Expr, ScriptError> {
        let mut left = self.and()?;
        while self.is_kw("or") {
            let pos = self.bump().pos;
            let right = self.and()?;
            left = binary(BinOp::Or, left, right, pos);
        }
        Ok(left)
    }

    fn and(&mut self) -> Result<Expr, ScriptError> {
        let mut left = self.not()?;
        while self.is_kw("and") {
            let pos = self.bump().pos;
            let right = self.not()?;
            left = binary(BinOp::And, left, right, pos);
        }
        Ok(left)
    }

    fn not(&mut self) -> Result<Expr, ScriptError> {
        if self.is_kw("not") {
            let pos = self.bump().pos;
            let inner = self.nested(Self::not)?;
            return Ok(Expr {
                kind: ExprKind::Not(Box::new(inner)),
                pos,
            });
        }
        self.cmp()
    }

    fn cmp(&mut self) -> Result<Expr, ScriptError> {
        let left = self.sum()?;
        let op = match self.peek().tok {
            Tok::Op("==") => BinOp::Eq,
            Tok::Op("!=") => BinOp::Ne,
            Tok::Op("<") => BinOp::Lt,
            Tok::Op("<=") => BinOp::Le,
            Tok::Op(">") => BinOp::Gt,
            Tok::Op(">=") => BinOp::Ge,
            _ => return Ok(left),
        };
        let pos = self.bump().pos;
        let right = self.sum()?;
        Ok(binary(op, left, right, pos))
    }

    fn sum(&mut self) -> Result<Expr, ScriptError> {
        let mut left = self.term()?;
        loop {
            let op = match self.peek().tok {
                Tok::Op("+") => BinOp::Add,
                Tok::Op("-") => BinOp::Sub,
                _ => return Ok(left),
            };
            let pos = self.bump().pos;
            let right = self.term()?;
            left = binary(op, left, right, pos);
        }
    }

    fn term(&mut self) -> Result<Expr, ScriptError> {
        let mut left = self.unary()?;
        loop {
            let op = match self.peek().tok {
                Tok::Op("*") => BinOp::Mul,
                Tok::Op("/") => BinOp::Div,
                Tok::Op("%") => BinOp::Rem,
                _ => return Ok(left),
            };
            let pos = self.bump().pos;
            let right = self.unary()?;
            left = binary(op, left, right, pos);
        }
    }

    fn unary(&mut self) -> Result<Expr, ScriptError> {
        if self.is_op("-") {
            let pos = self.bump().pos;
            let inner = self.nested(Self::unary)?;
            return Ok(Expr {
                kind: ExprKind::Neg(Box::new(inner)),
                pos,
            });
        }
        if self.is_op("+") {
            self.bump();
            return self.nested(Self::unary);
        }
        self.postfix()
    }

    fn postfix(&mut self) -> Result<Expr, ScriptError> {
        let mut e = self.atom()?;
        while self.is_op("[") {
            let pos = self.bump().pos;
            let index = self.expr()?;
            self.expect_op("]")?;
            e = Expr {
                kind: ExprKind::Index(Box::new(e), Box::new(index)),
                pos,
            };
        }
        Ok(e)
    }

    fn list(&mut self, close: &str) -> Result<Vec<Expr>, ScriptError> {
        let mut items = Vec::new();
        if self.is_op(close) {
            self.bump();
            return Ok(items);
        }
        loop {
            items.push(self.expr()?);
            if self.is_op(",") {
                self.bump();
            } else {
                self.expect_op(close)?;
                return Ok(items);
            }
        }
    }

    fn atom(&mut self) -> Result<Expr, ScriptError> {
        let t = self.peek().clone();
        let pos = t.pos;
        let kind = match t.tok {
            Tok::Int(v) => {
                self.bump();
                ExprKind::Int(v)
            }
            Tok::Float(v) => {
                self.bump();
                ExprKind::Float(v)
            }
            Tok::Str(s) => {
                self.bump();
                ExprKind::Str(s)
            }
            Tok::Kw("True") => {
                self.bump();
                ExprKind::Bool(true)
            }
            Tok::Kw("False") => {
                self.bump();
                ExprKind::Bool(false)
            }
            Tok::Op("[") => {
                self.bump();
                ExprKind::List(self.list("]")?)
            }
            Tok::PoseOpen if self.params.iter().any(|n| n == "p") => {
                // `p[i]` where `p` is a parameter: an index, not a pose literal.
                self.bump();
                let index = self.expr()?;
                self.expect_op("]")?;
                ExprKind::Index(
                    Box::new(Expr {
                        kind: ExprKind::Var("p".into()),
                        pos,
                    }),
                    Box::new(index),
                )
            }
            Tok::PoseOpen => {
                self.bump();
                ExprKind::Pose(self.list("]")?)
            }
            Tok::Kw("run") => {
                self.bump();
                let name = self.ident()?;
                self.expect_op("(")?;
                self.expect_op(")")?;
                ExprKind::Run(name)
            }
            Tok::Op("(") => {
                self.bump();
                let e = self.expr()?;
                self.expect_op(")")?;
                return Ok(e);
            }
            Tok::Ident(name) => {
                self.bump();
                if self.is_op("(") {
                    self.bump();
                    ExprKind::Call(name, self.args()?)
                } else {
                    ExprKind::Var(name)
                }
            }
            _ => return Err(self.unexpected()),
        };
        Ok(Expr { kind, pos })
    }

    fn args(&mut self) -> Result<Vec<Arg>, ScriptError> {
        let mut args = Vec::new();
        if self.is_op(")") {
            self.bump();
            return Ok(args);
        }
        loop {
            let name = match (&self.peek().tok, &self.peek2().tok) {
                (Tok::Ident(n), Tok::Op("=")) => {
                    let n = n.clone();
                    self.bump();
                    self.bump();
                    Some(n)
                }
                _ => None,
            };
            let value = self.expr()?;
            args.push(Arg { name, value });
            if self.is_op(",") {
                self.bump();
            } else {
                self.expect_op(")")?;
                return Ok(args);
            }
        }
    }
}

fn binary(op: BinOp, left: Expr, right: Expr, pos: Pos) -> Expr {
    Expr {
        kind: ExprKind::Binary(op, Box::new(left), Box::new(right)),
        pos,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_program_with_control_flow() {
        let p = parse(
            "def prog():\n  x = 1\n  while x < 3:\n    x = x + 1\n  end\n  if x == 3:\n    textmsg(\"ok\")\n  elif x > 3:\n    halt\n  else:\n    pass\n  end\nend\n",
        )
        .unwrap();
        assert_eq!(p.name, "prog");
        assert!(!p.secondary);
        assert_eq!(p.body.len(), 3);
        assert!(matches!(p.body[1].kind, StmtKind::While { .. }));
        match &p.body[2].kind {
            StmtKind::If {
                branches,
                otherwise,
            } => {
                assert_eq!(branches.len(), 2);
                assert!(otherwise.is_some());
            }
            other => panic!("not an if: {other:?}"),
        }
    }

    #[test]
    fn precedence_and_named_arguments() {
        let p = parse("movej([0, 1 + 2 * 3, -1], a=1.4, v=0.5)\n").unwrap();
        assert_eq!(p.name, "script");
        let StmtKind::Expr(Expr {
            kind: ExprKind::Call(name, args),
            ..
        }) = &p.body[0].kind
        else {
            panic!("not a call")
        };
        assert_eq!(name, "movej");
        assert_eq!(args.len(), 3);
        assert_eq!(args[1].name.as_deref(), Some("a"));
        let ExprKind::List(items) = &args[0].value.kind else {
            panic!("not a list")
        };
        let ExprKind::Binary(BinOp::Add, _, right) = &items[1].kind else {
            panic!("not +")
        };
        assert!(matches!(right.kind, ExprKind::Binary(BinOp::Mul, _, _)));
    }

    #[test]
    fn syntax_errors_carry_line_and_column() {
        let e = parse("def p():\n  x = 1\n  y = (2 +\nend\n").unwrap_err();
        // The open parenthesis swallows the newline; `end` is where it breaks.
        assert_eq!(e.pos, Pos { line: 4, col: 1 });
        let e = parse("def p():\n  x = = 2\nend\n").unwrap_err();
        assert_eq!(e.pos, Pos { line: 2, col: 7 });
        let e = parse("def p():\n  while True:\n    sync()\n").unwrap_err();
        assert!(e.message.contains("end of script"), "{}", e.message);
    }

    #[test]
    fn index_assignment_and_sec_programs() {
        let p = parse("sec s():\n  q = [1, 2]\n  q[0] = 3\nend").unwrap();
        assert!(p.secondary);
        assert!(matches!(
            &p.body[1].kind,
            StmtKind::Assign { index: Some(_), .. }
        ));
    }

    #[test]
    fn deep_nesting_is_an_error_not_a_stack_overflow() {
        for src in [
            "(".repeat(100_000),
            "-".repeat(100_000) + "1",
            "x = ".to_string() + &"[".repeat(50_000),
            "not ".repeat(50_000) + "True",
            "if True:\n".repeat(10_000),
        ] {
            let e = parse(&src).unwrap_err();
            assert_eq!(e.kind, super::super::ScriptErrorKind::Syntax);
        }
        assert!(parse(&format!("x = {}1{}", "(".repeat(30), ")".repeat(30))).is_ok());
    }

    #[test]
    fn random_token_soup_never_panics() {
        use rand::{Rng, SeedableRng};
        let words = [
            "def", "sec", "end", "if", "elif", "else", "while", "(", ")", "[", "]", "p[", ",", ":",
            "=", "==", "+", "-", "*", "/", "%", "1", "2.5", "x", "q", "movej", "sleep", "\"s\"",
            "True", "not", "and", "\n", "\n  ", "#c\n", "break", "halt",
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..3000 {
            let n = rng.gen_range(1..40);
            let src: String = (0..n)
                .map(|_| words[rng.gen_range(0..words.len())])
                .collect::<Vec<_>>()
                .join(" ");
            let _ = parse(&src);
            let bytes: Vec<u8> = (0..n).map(|_| rng.gen()).collect();
            let _ = parse(&String::from_utf8_lossy(&bytes));
        }
    }

    #[test]
    fn trailing_text_after_end_is_refused() {
        assert!(parse("def p():\n  sync()\nend\nfoo\n").is_err());
    }
}
