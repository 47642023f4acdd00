//! Parameters and expression evaluation, with LinuxCNC's semantics.
//!
//! Numbered parameters `#1`..`#5602` live in one table; `#1`..`#30` are saved and restored
//! around each subroutine call (they carry the call's arguments). Named parameters are local
//! to the subroutine that sets them unless their name starts with `_`, which makes them
//! global. Angles are degrees. Comparisons use LinuxCNC's tolerance of 1e-4 for `EQ`/`NE`.

use crate::syntax::{BinOp, Expr, ExprId, Func, ParamRef, Program};
use std::collections::HashMap;

/// The highest numbered parameter (LinuxCNC's `RS274NGC_MAX_PARAMETERS - 1`).
pub const MAX_PARAM: usize = 5602;

/// LinuxCNC's `TOLERANCE_EQUAL`.
const TOLERANCE_EQUAL: f64 = 0.0001;

/// Why an expression could not be evaluated. The caller attaches the span.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalError(pub String);

/// The parameter tables.
#[derive(Debug, Clone)]
pub struct Params {
    numbered: Vec<f64>,
    /// Named parameters, one map per call level; index 0 is the main program.
    locals: Vec<HashMap<Box<str>, f64>>,
    globals: HashMap<Box<str>, f64>,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            numbered: vec![0.0; MAX_PARAM + 1],
            locals: vec![HashMap::new()],
            globals: HashMap::new(),
        }
    }
}

/// Values the interpreter computes on demand for read-only parameters (`#<_x>`, `#5420`, …).
pub trait Machine {
    /// A predefined read-only named parameter (`_x`, `_metric`, …), if `name` is one.
    fn predefined(&self, name: &str) -> Option<f64>;
    /// A read-only numbered parameter computed from the state (`#5420`..`#5428`), if `n` is one.
    fn computed(&self, n: usize) -> Option<f64>;
}

impl Params {
    pub fn get(&self, n: usize) -> f64 {
        self.numbered.get(n).copied().unwrap_or(0.0)
    }

    pub fn set(&mut self, n: usize, v: f64) {
        if let Some(p) = self.numbered.get_mut(n) {
            *p = v;
        }
    }

    pub fn set_named(&mut self, name: &str, v: f64) {
        if name.starts_with('_') {
            self.globals.insert(name.into(), v);
        } else if let Some(scope) = self.locals.last_mut() {
            scope.insert(name.into(), v);
        }
    }

    fn get_named(&self, name: &str) -> Option<f64> {
        if name.starts_with('_') {
            self.globals.get(name).copied()
        } else {
            self.locals.last().and_then(|s| s.get(name).copied())
        }
    }

    /// Enters a subroutine: saves `#1`..`#30`, sets them to the arguments (the rest to 0) and
    /// opens a new scope for local named parameters. Returns the saved values for [`Self::leave`].
    pub fn enter(&mut self, args: &[f64]) -> [f64; 30] {
        let mut saved = [0.0; 30];
        saved.copy_from_slice(&self.numbered[1..31]);
        for i in 0..30 {
            self.numbered[i + 1] = args.get(i).copied().unwrap_or(0.0);
        }
        self.locals.push(HashMap::new());
        saved
    }

    /// Leaves a subroutine, restoring what [`Self::enter`] saved.
    pub fn leave(&mut self, saved: &[f64; 30]) {
        self.numbered[1..31].copy_from_slice(saved);
        if self.locals.len() > 1 {
            self.locals.pop();
        }
    }

    /// Resolves a parameter reference to a settable target.
    pub fn target(
        &self,
        prog: &Program,
        r: ParamRef,
        m: &dyn Machine,
    ) -> Result<Target, EvalError> {
        match r {
            ParamRef::Named(id) => Ok(Target::Named(prog.name(id).into())),
            ParamRef::Numbered(e) => {
                let v = self.eval(prog, e, m)?;
                Ok(Target::Numbered(param_index(v)?))
            }
        }
    }

    pub fn assign(&mut self, t: &Target, v: f64) {
        match t {
            Target::Numbered(n) => self.set(*n, v),
            Target::Named(name) => self.set_named(name, v),
        }
    }

    fn read(&self, prog: &Program, r: ParamRef, m: &dyn Machine) -> Result<f64, EvalError> {
        match r {
            ParamRef::Named(id) => {
                let name = prog.name(id);
                if let Some(v) = self.get_named(name) {
                    return Ok(v);
                }
                m.predefined(name)
                    .ok_or_else(|| EvalError(format!("named parameter #<{name}> is not defined")))
            }
            ParamRef::Numbered(e) => {
                let n = param_index(self.eval(prog, e, m)?)?;
                Ok(m.computed(n).unwrap_or_else(|| self.get(n)))
            }
        }
    }

    /// Evaluates an expression.
    pub fn eval(&self, prog: &Program, id: ExprId, m: &dyn Machine) -> Result<f64, EvalError> {
        let err = |s: &str| Err(EvalError(s.to_string()));
        Ok(match *prog.expr(id) {
            Expr::Number(v) => v,
            Expr::Param(r) => self.read(prog, r, m)?,
            Expr::Neg(e) => -self.eval(prog, e, m)?,
            Expr::Exists(n) => {
                let name = prog.name(n);
                if self.get_named(name).is_some() || m.predefined(name).is_some() {
                    1.0
                } else {
                    0.0
                }
            }
            Expr::Atan(y, x) => {
                let y = self.eval(prog, y, m)?;
                let x = self.eval(prog, x, m)?;
                y.atan2(x).to_degrees()
            }
            Expr::Unary(f, e) => {
                let v = self.eval(prog, e, m)?;
                match f {
                    Func::Abs => v.abs(),
                    Func::Acos => {
                        if !(-1.0..=1.0).contains(&v) {
                            return err("argument to acos out of range [-1, 1]");
                        }
                        v.acos().to_degrees()
                    }
                    Func::Asin => {
                        if !(-1.0..=1.0).contains(&v) {
                            return err("argument to asin out of range [-1, 1]");
                        }
                        v.asin().to_degrees()
                    }
                    Func::Cos => v.to_radians().cos(),
                    Func::Sin => v.to_radians().sin(),
                    Func::Tan => v.to_radians().tan(),
                    Func::Exp => v.exp(),
                    Func::Fix => v.floor(),
                    Func::Fup => v.ceil(),
                    Func::Round => v.round(),
                    Func::Ln => {
                        if v <= 0.0 {
                            return err("argument to ln must be positive");
                        }
                        v.ln()
                    }
                    Func::Sqrt => {
                        if v < 0.0 {
                            return err("argument to sqrt is negative");
                        }
                        v.sqrt()
                    }
                }
            }
            Expr::Binary(op, a, b) => {
                let a = self.eval(prog, a, m)?;
                let b = self.eval(prog, b, m)?;
                let truth = |t: bool| if t { 1.0 } else { 0.0 };
                match op {
                    BinOp::Pow => {
                        if a < 0.0 && b.fract() != 0.0 {
                            return err(
                                "attempt to raise a negative number to a non-integer power",
                            );
                        }
                        a.powf(b)
                    }
                    BinOp::Mul => a * b,
                    BinOp::Div => {
                        if b == 0.0 {
                            return err("attempt to divide by zero");
                        }
                        a / b
                    }
                    BinOp::Mod => {
                        if b == 0.0 {
                            return err("attempt to take a value modulo zero");
                        }
                        let r = a % b;
                        if r < 0.0 { r + b.abs() } else { r }
                    }
                    BinOp::Add => a + b,
                    BinOp::Sub => a - b,
                    BinOp::Eq => truth((a - b).abs() < TOLERANCE_EQUAL),
                    BinOp::Ne => truth((a - b).abs() >= TOLERANCE_EQUAL),
                    BinOp::Gt => truth(a > b),
                    BinOp::Ge => truth(a >= b),
                    BinOp::Lt => truth(a < b),
                    BinOp::Le => truth(a <= b),
                    BinOp::And => truth(a != 0.0 && b != 0.0),
                    BinOp::Or => truth(a != 0.0 || b != 0.0),
                    BinOp::Xor => truth((a != 0.0) != (b != 0.0)),
                }
            }
        })
    }
}

/// A settable parameter.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    Numbered(usize),
    Named(Box<str>),
}

fn param_index(v: f64) -> Result<usize, EvalError> {
    let n = v.round();
    if (v - n).abs() > 1e-4 || !(1.0..=MAX_PARAM as f64).contains(&n) {
        return Err(EvalError(format!(
            "parameter number {v} is out of range (expected an integer 1..{MAX_PARAM})"
        )));
    }
    Ok(n as usize)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::syntax::{Value, parse};

    struct NoMachine;
    impl Machine for NoMachine {
        fn predefined(&self, _: &str) -> Option<f64> {
            None
        }
        fn computed(&self, _: usize) -> Option<f64> {
            None
        }
    }

    fn eval(src: &str) -> Result<f64, EvalError> {
        let prog = parse(format!("X{src}").as_bytes());
        assert!(prog.diagnostics().is_empty(), "{:?}", prog.diagnostics());
        let Some(w) = prog.items()[0].word() else {
            panic!()
        };
        match w.value {
            Value::Number(v) => Ok(v),
            Value::Expr(e) => Params::default().eval(&prog, e, &NoMachine),
        }
    }

    #[test]
    fn operators_and_functions() {
        assert_eq!(eval("[1+2*3]").unwrap(), 7.0);
        assert_eq!(eval("[2**3**2]").unwrap(), 64.0); // left-associative, as LinuxCNC
        assert_eq!(eval("[-7 mod 3]").unwrap(), 2.0);
        assert_eq!(eval("[1 eq 1.00001]").unwrap(), 1.0);
        assert_eq!(eval("[1 lt 2 and 3 gt 4]").unwrap(), 0.0);
        assert_eq!(eval("[1 or 0 xor 1]").unwrap(), 0.0);
        assert!((eval("[sin[30]]").unwrap() - 0.5).abs() < 1e-12);
        assert!((eval("[atan[1]/[1]]").unwrap() - 45.0).abs() < 1e-12);
        assert_eq!(
            eval("[fix[-1.5] + fup[1.2] + round[2.5] + abs[-1]]").unwrap(),
            4.0
        );
        assert!(eval("[1/0]").is_err());
        assert!(eval("[sqrt[-1]]").is_err());
        assert!(eval("[#<undefined>]").is_err());
        assert_eq!(eval("[exists[#<undefined>]]").unwrap(), 0.0);
    }
}
