//! Formula text → [`Formula`], by REQUIREMENTS.md's grammar:
//!
//! ```text
//! formula  := implies
//! implies  := or ( "->" implies )?
//! or       := and ( "or" and )*
//! and      := unary ( "and" unary )*
//! unary    := "not" unary | ("always" | "eventually") interval? unary
//!           | "rose" "(" formula ")" | atom | "(" formula ")"
//! interval := "[" number "," number "]"
//! atom     := expr ( "<" | "<=" | ">" | ">=" ) expr
//! expr     := term ( ("+" | "-") term )*
//! term     := factor ( ("*" | "/") factor )*
//! factor   := number | signal | "abs" "(" expr ")" | "-" factor | "(" expr ")"
//! ```
//!
//! A `(` where a formula may start is read as the start of an atom when one
//! parses from there, else as a parenthesised formula; the error reported is
//! the one that got furthest. Every refusal names the 1-based column of its
//! first bad token.

use super::Signal;

/// Longest formula text (characters).
pub const MAX_LEN: usize = 4096;
/// Deepest nesting of operators and parentheses.
pub const MAX_DEPTH: usize = 64;

/// A comparison of an atom.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cmp {
    /// `<`
    Lt,
    /// `<=`
    Le,
    /// `>`
    Gt,
    /// `>=`
    Ge,
}

/// An arithmetic expression over signals.
#[derive(Clone, Debug, PartialEq)]
pub enum Expr {
    /// A decimal literal.
    Num(f64),
    /// A signal.
    Sig(Signal),
    /// `abs(x)`.
    Abs(Box<Expr>),
    /// `-x`.
    Neg(Box<Expr>),
    /// `x + y`.
    Add(Box<Expr>, Box<Expr>),
    /// `x - y`.
    Sub(Box<Expr>, Box<Expr>),
    /// `x * y`.
    Mul(Box<Expr>, Box<Expr>),
    /// `x / y` (`y` holds no signal and is not zero).
    Div(Box<Expr>, Box<Expr>),
}

/// A time interval `[a, b]` (s), `0 ≤ a ≤ b`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    /// Start (s).
    pub a: f64,
    /// End (s).
    pub b: f64,
}

/// A parsed formula.
#[derive(Clone, Debug, PartialEq)]
pub enum Formula {
    /// `lhs cmp rhs`.
    Atom(Expr, Cmp, Expr),
    /// `not φ`.
    Not(Box<Formula>),
    /// `φ and ψ`.
    And(Box<Formula>, Box<Formula>),
    /// `φ or ψ`.
    Or(Box<Formula>, Box<Formula>),
    /// `φ -> ψ`.
    Implies(Box<Formula>, Box<Formula>),
    /// `always[a, b] φ` (`None`: the whole run).
    Always(Option<Interval>, Box<Formula>),
    /// `eventually[a, b] φ` (`None`: the whole run).
    Eventually(Option<Interval>, Box<Formula>),
    /// `rose(φ)`.
    Rose(Box<Formula>),
}

impl Formula {
    /// The window `[a, min(b, t_end)]` (s) of the outermost `always` or
    /// `eventually` (found through `not`, `and`, `or` and `->`) that holds
    /// `at`, the time of the sample deciding the robustness at 0: the window
    /// that sample was taken from. `None` when an atom or `rose` at time 0
    /// decides (no temporal operator holds `at`).
    pub fn deciding_window(&self, at: f64, t_end: f64) -> Option<(f64, f64)> {
        let eps = 1e-9 * t_end.max(1.0);
        match self {
            Formula::Atom(..) | Formula::Rose(_) => None,
            Formula::Not(f) => f.deciding_window(at, t_end),
            Formula::And(a, b) | Formula::Or(a, b) | Formula::Implies(a, b) => {
                a.deciding_window(at, t_end).or_else(|| b.deciding_window(at, t_end))
            }
            Formula::Always(i, _) | Formula::Eventually(i, _) => {
                let (a, b) = i.map_or((0.0, t_end), |i| (i.a, i.b.min(t_end)));
                (at >= a - eps && at <= b + eps).then_some((a, b))
            }
        }
    }
}

impl Expr {
    fn constants(&self, out: &mut Vec<f64>) {
        match self {
            Expr::Num(x) => out.push(x.abs()),
            Expr::Sig(_) => {}
            Expr::Abs(a) | Expr::Neg(a) => a.constants(out),
            Expr::Add(a, b) | Expr::Sub(a, b) | Expr::Mul(a, b) | Expr::Div(a, b) => {
                a.constants(out);
                b.constants(out);
            }
        }
    }

    fn signals(&self, out: &mut Vec<Signal>) {
        match self {
            Expr::Num(_) => {}
            Expr::Sig(s) => out.push(*s),
            Expr::Abs(a) | Expr::Neg(a) => a.signals(out),
            Expr::Add(a, b) | Expr::Sub(a, b) | Expr::Mul(a, b) | Expr::Div(a, b) => {
                a.signals(out);
                b.signals(out);
            }
        }
    }

    /// Its value when it holds no signal.
    fn constant(&self) -> Option<f64> {
        Some(match self {
            Expr::Num(x) => *x,
            Expr::Sig(_) => return None,
            Expr::Abs(a) => a.constant()?.abs(),
            Expr::Neg(a) => -a.constant()?,
            Expr::Add(a, b) => a.constant()? + b.constant()?,
            Expr::Sub(a, b) => a.constant()? - b.constant()?,
            Expr::Mul(a, b) => a.constant()? * b.constant()?,
            Expr::Div(a, b) => a.constant()? / b.constant()?,
        })
    }
}

impl Formula {
    fn visit_atoms<'a>(&'a self, f: &mut impl FnMut(&'a Expr, &'a Expr)) {
        match self {
            Formula::Atom(l, _, r) => f(l, r),
            Formula::Not(a) | Formula::Always(_, a) | Formula::Eventually(_, a) | Formula::Rose(a) => a.visit_atoms(f),
            Formula::And(a, b) | Formula::Or(a, b) | Formula::Implies(a, b) => {
                a.visit_atoms(f);
                b.visit_atoms(f);
            }
        }
    }

    /// The default scale: the largest absolute numeric constant among the
    /// atoms (1 if there is none, or if it is 0).
    pub fn default_scale(&self) -> f64 {
        let mut c = Vec::new();
        self.visit_atoms(&mut |l, r| {
            l.constants(&mut c);
            r.constants(&mut c);
        });
        let m = c.into_iter().fold(0.0, f64::max);
        if m > 0.0 && m.is_finite() { m } else { 1.0 }
    }

    /// The signals the formula reads, each once, in [`Signal::ALL`] order.
    pub fn signals(&self) -> Vec<Signal> {
        let mut s = Vec::new();
        self.visit_atoms(&mut |l, r| {
            l.signals(&mut s);
            r.signals(&mut s);
        });
        s.sort();
        s.dedup();
        s
    }

    /// The signal whose unit its robustness is in: the first signal its
    /// atoms read that is not a time or the 0/1 `engaged` (those stand in
    /// guards: `rose(engaged > 0.5) -> … abs(e) <= 1` is in newtons), else
    /// the first one.
    pub fn first_signal(&self) -> Option<Signal> {
        let mut s = Vec::new();
        self.visit_atoms(&mut |l, r| {
            l.signals(&mut s);
            r.signals(&mut s);
        });
        s.iter().copied().find(|x| !matches!(x, Signal::T | Signal::Engaged)).or(s.first().copied())
    }

    /// The intervals of the outermost temporal operators (reached from the
    /// root through `not`, `and`, `or` and `->` only); `None` for one
    /// without an interval.
    pub fn outermost_windows(&self) -> Vec<Option<Interval>> {
        match self {
            Formula::Always(w, _) | Formula::Eventually(w, _) => vec![*w],
            Formula::Not(a) => a.outermost_windows(),
            Formula::And(a, b) | Formula::Or(a, b) | Formula::Implies(a, b) => {
                let mut v = a.outermost_windows();
                v.extend(b.outermost_windows());
                v
            }
            Formula::Atom(..) | Formula::Rose(_) => Vec::new(),
        }
    }
}

/// Why a formula does not parse: the 1-based column of the first bad token
/// and what is wrong there.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("column {column}: {reason}")]
pub struct ParseError {
    /// 1-based column (in characters) of the first bad token.
    pub column: usize,
    /// What is wrong.
    pub reason: String,
}

#[derive(Clone, Debug, PartialEq)]
enum Tok {
    Num(f64),
    Ident(String),
    Sym(&'static str),
    End,
}

#[derive(Clone, Debug)]
struct Token {
    tok: Tok,
    text: String,
    column: usize,
}

const SYMBOLS: [&str; 13] = ["->", "<=", ">=", "<", ">", "+", "-", "*", "/", "(", ")", "[", "]"];
const KEYWORDS: [&str; 7] = ["not", "and", "or", "always", "eventually", "rose", "abs"];

fn lex(text: &str) -> Result<Vec<Token>, ParseError> {
    let chars: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let column = i + 1;
        if c.is_whitespace() {
            i += 1;
            continue;
        }
        if c.is_ascii_digit() || (c == '.' && chars.get(i + 1).is_some_and(char::is_ascii_digit)) {
            let start = i;
            while i < chars.len() && chars[i].is_ascii_digit() {
                i += 1;
            }
            if i < chars.len() && chars[i] == '.' {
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
                    while j < chars.len() && chars[j].is_ascii_digit() {
                        j += 1;
                    }
                    i = j;
                }
            }
            let s: String = chars[start..i].iter().collect();
            let v: f64 = s.parse().map_err(|_| ParseError { column, reason: format!("'{s}' is not a number") })?;
            if !v.is_finite() {
                return Err(ParseError { column, reason: format!("'{s}' is not a finite number") });
            }
            out.push(Token { tok: Tok::Num(v), text: s, column });
            continue;
        }
        if c.is_ascii_alphabetic() || c == '_' {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            let s: String = chars[start..i].iter().collect();
            out.push(Token { tok: Tok::Ident(s.clone()), text: s, column });
            continue;
        }
        if c == ',' {
            out.push(Token { tok: Tok::Sym(","), text: ",".into(), column });
            i += 1;
            continue;
        }
        let rest: String = chars[i..chars.len().min(i + 2)].iter().collect();
        match SYMBOLS.iter().find(|s| rest.starts_with(**s)) {
            Some(s) => {
                out.push(Token { tok: Tok::Sym(s), text: s.to_string(), column });
                i += s.chars().count();
            }
            None => return Err(ParseError { column, reason: format!("unexpected character '{c}'") }),
        }
    }
    out.push(Token { tok: Tok::End, text: String::new(), column: chars.len() + 1 });
    Ok(out)
}

struct Parser {
    toks: Vec<Token>,
    at: usize,
    depth: usize,
}

type P<T> = Result<T, ParseError>;

impl Parser {
    fn peek(&self) -> &Token {
        &self.toks[self.at]
    }

    fn is_sym(&self, s: &str) -> bool {
        matches!(&self.peek().tok, Tok::Sym(x) if *x == s)
    }

    fn is_word(&self, w: &str) -> bool {
        matches!(&self.peek().tok, Tok::Ident(s) if s == w)
    }

    /// The text of the previous token, for "after 'x'".
    fn after(&self) -> String {
        match self.at.checked_sub(1) {
            Some(p) => format!(" after '{}'", self.toks[p].text),
            None => " at the start".into(),
        }
    }

    fn fail<T>(&self, what: &str) -> P<T> {
        let t = self.peek();
        let found = if t.tok == Tok::End { String::new() } else { format!(", found '{}'", t.text) };
        Err(ParseError { column: t.column, reason: format!("expected {what}{}{found}", self.after()) })
    }

    fn expect(&mut self, s: &str) -> P<()> {
        if self.is_sym(s) {
            self.at += 1;
            Ok(())
        } else {
            self.fail(&format!("'{s}'"))
        }
    }

    /// `f` one level deeper, refused past [`MAX_DEPTH`]; the depth is
    /// restored whatever `f` gives, so a reading abandoned for another
    /// leaves none behind.
    fn nested<T>(&mut self, f: impl FnOnce(&mut Self) -> P<T>) -> P<T> {
        self.depth += 1;
        let out = if self.depth > MAX_DEPTH {
            let column = self.peek().column;
            Err(ParseError { column, reason: format!("nested more than {MAX_DEPTH} deep") })
        } else {
            f(self)
        };
        self.depth -= 1;
        out
    }

    fn formula(&mut self) -> P<Formula> {
        self.nested(Self::implies)
    }

    fn implies(&mut self) -> P<Formula> {
        let l = self.or()?;
        if self.is_sym("->") {
            self.at += 1;
            let r = self.nested(Self::implies)?;
            return Ok(Formula::Implies(Box::new(l), Box::new(r)));
        }
        Ok(l)
    }

    fn or(&mut self) -> P<Formula> {
        let mut l = self.and()?;
        while self.is_word("or") {
            self.at += 1;
            let r = self.and()?;
            l = Formula::Or(Box::new(l), Box::new(r));
        }
        Ok(l)
    }

    fn and(&mut self) -> P<Formula> {
        let mut l = self.unary()?;
        while self.is_word("and") {
            self.at += 1;
            let r = self.unary()?;
            l = Formula::And(Box::new(l), Box::new(r));
        }
        Ok(l)
    }

    fn unary(&mut self) -> P<Formula> {
        self.nested(Self::unary_inner)
    }

    fn unary_inner(&mut self) -> P<Formula> {
        if self.is_word("not") {
            self.at += 1;
            return Ok(Formula::Not(Box::new(self.unary()?)));
        }
        for (word, always) in [("always", true), ("eventually", false)] {
            if self.is_word(word) {
                self.at += 1;
                let w = if self.is_sym("[") { Some(self.interval()?) } else { None };
                let body = Box::new(self.unary()?);
                return Ok(if always { Formula::Always(w, body) } else { Formula::Eventually(w, body) });
            }
        }
        if self.is_word("rose") {
            self.at += 1;
            self.expect("(")?;
            let f = self.formula()?;
            self.expect(")")?;
            return Ok(Formula::Rose(Box::new(f)));
        }
        if self.is_sym("(") {
            // An atom that starts with a parenthesised expression, or a
            // parenthesised formula: whichever parses; else the error that
            // got further.
            let start = self.at;
            let as_atom = self.atom();
            if as_atom.is_ok() {
                return as_atom;
            }
            let atom_at = self.at;
            self.at = start;
            self.at += 1;
            let as_formula = self.formula().and_then(|f| self.expect(")").map(|_| f));
            return match (as_formula, as_atom) {
                (Ok(f), _) => Ok(f),
                (Err(fe), Err(ae)) => {
                    Err(if ae.column > fe.column || (ae.column == fe.column && atom_at > self.at) { ae } else { fe })
                }
                (Err(fe), Ok(_)) => Err(fe),
            };
        }
        self.atom()
    }

    fn interval(&mut self) -> P<Interval> {
        let column = self.peek().column;
        self.expect("[")?;
        let a = self.bound()?;
        self.expect(",")?;
        let b = self.bound()?;
        self.expect("]")?;
        if a < 0.0 || b < 0.0 {
            return Err(ParseError { column, reason: format!("interval [{a}, {b}] has a negative bound") });
        }
        if a > b {
            return Err(ParseError { column, reason: format!("interval [{a}, {b}] starts after it ends (a > b)") });
        }
        Ok(Interval { a, b })
    }

    fn bound(&mut self) -> P<f64> {
        let neg = self.is_sym("-");
        if neg {
            self.at += 1;
        }
        match self.peek().tok {
            Tok::Num(v) => {
                self.at += 1;
                Ok(if neg { -v } else { v })
            }
            _ => self.fail("a number"),
        }
    }

    fn atom(&mut self) -> P<Formula> {
        let l = self.expr()?;
        let cmp = match &self.peek().tok {
            Tok::Sym("<") => Cmp::Lt,
            Tok::Sym("<=") => Cmp::Le,
            Tok::Sym(">") => Cmp::Gt,
            Tok::Sym(">=") => Cmp::Ge,
            _ => return self.fail("a comparison (<, <=, >, >=)"),
        };
        self.at += 1;
        let r = self.expr()?;
        Ok(Formula::Atom(l, cmp, r))
    }

    fn expr(&mut self) -> P<Expr> {
        let mut l = self.term()?;
        loop {
            if self.is_sym("+") {
                self.at += 1;
                l = Expr::Add(Box::new(l), Box::new(self.term()?));
            } else if self.is_sym("-") {
                self.at += 1;
                l = Expr::Sub(Box::new(l), Box::new(self.term()?));
            } else {
                return Ok(l);
            }
        }
    }

    fn term(&mut self) -> P<Expr> {
        let mut l = self.factor()?;
        loop {
            if self.is_sym("*") {
                self.at += 1;
                l = Expr::Mul(Box::new(l), Box::new(self.factor()?));
            } else if self.is_sym("/") {
                self.at += 1;
                let column = self.peek().column;
                let r = self.factor()?;
                match r.constant() {
                    None => return Err(ParseError { column, reason: "division by a signal is not allowed".into() }),
                    Some(c) if c == 0.0 || !c.is_finite() => {
                        return Err(ParseError { column, reason: "division by zero".into() });
                    }
                    Some(_) => {}
                }
                l = Expr::Div(Box::new(l), Box::new(r));
            } else {
                return Ok(l);
            }
        }
    }

    fn factor(&mut self) -> P<Expr> {
        self.nested(Self::factor_inner)
    }

    fn factor_inner(&mut self) -> P<Expr> {
        let t = self.peek().clone();
        match &t.tok {
            Tok::Num(v) => {
                self.at += 1;
                Ok(Expr::Num(*v))
            }
            Tok::Ident(w) if w == "abs" => {
                self.at += 1;
                self.expect("(")?;
                let e = self.expr()?;
                self.expect(")")?;
                Ok(Expr::Abs(Box::new(e)))
            }
            Tok::Ident(w) if !KEYWORDS.contains(&w.as_str()) => match Signal::from_name(w) {
                Some(s) => {
                    self.at += 1;
                    Ok(Expr::Sig(s))
                }
                None => Err(ParseError {
                    column: t.column,
                    reason: format!("unknown signal '{w}'; the known signals are {}", Signal::known()),
                }),
            },
            Tok::Sym("-") => {
                self.at += 1;
                Ok(Expr::Neg(Box::new(self.factor()?)))
            }
            Tok::Sym("(") => {
                self.at += 1;
                let e = self.expr()?;
                self.expect(")")?;
                Ok(e)
            }
            _ => self.fail("a number or a signal"),
        }
    }
}

/// Parses a formula (see the module doc for the grammar).
pub fn parse(text: &str) -> Result<Formula, ParseError> {
    let n = text.chars().count();
    if n > MAX_LEN {
        return Err(ParseError { column: MAX_LEN + 1, reason: format!("longer than {MAX_LEN} characters") });
    }
    let toks = lex(text)?;
    let mut p = Parser { toks, at: 0, depth: 0 };
    if p.peek().tok == Tok::End {
        return Err(ParseError { column: 1, reason: "the formula is empty".into() });
    }
    let f = p.formula()?;
    if p.peek().tok != Tok::End {
        let t = p.peek();
        return Err(ParseError { column: t.column, reason: format!("unexpected '{}' after the formula", t.text) });
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sig(s: Signal) -> Box<Expr> {
        Box::new(Expr::Sig(s))
    }

    #[test]
    fn the_deciding_window_is_the_outermost_operators_that_holds_the_sample() {
        let w = |f: &str, at: f64| parse(f).unwrap().deciding_window(at, 3.0);
        assert_eq!(w("always[1.5, 10] abs(e) < 0.5", 2.0), Some((1.5, 3.0)));
        assert_eq!(w("always f <= 80", 0.7), Some((0.0, 3.0)));
        assert_eq!(w("not eventually[0, 1.2] f > 1", 1.2), Some((0.0, 1.2)));
        // Of two operators, the one whose window holds the sample.
        let two = "eventually[0, 1] f > 1 and always[2, 2.5] f < 20";
        assert_eq!(w(two, 2.25), Some((2.0, 2.5)));
        assert_eq!(w(two, 0.5), Some((0.0, 1.0)));
        // An atom at time 0 decides: no window.
        assert_eq!(w("f > 1 and always[2, 2.5] f < 20", 0.0), None);
        assert_eq!(w("rose(f > 1)", 0.0), None);
        // A nested operator's window is relative: the outermost one is given.
        assert_eq!(w("always[1, 2] eventually[0, 0.5] f > 1", 1.4), Some((1.0, 2.0)));
    }

    #[test]
    fn the_examples_parse_to_their_trees() {
        let f = parse("always[1.5, 10] abs(f - F_d) < 0.5").unwrap();
        assert_eq!(
            f,
            Formula::Always(
                Some(Interval { a: 1.5, b: 10.0 }),
                Box::new(Formula::Atom(
                    Expr::Abs(Box::new(Expr::Sub(sig(Signal::F), sig(Signal::Fd)))),
                    Cmp::Lt,
                    Expr::Num(0.5)
                ))
            )
        );
        assert_eq!(f.default_scale(), 0.5);
        let g = parse("always (rose(f > 1) -> eventually[0, 0.3] always[0, 1] abs(e) <= 0.5)").unwrap();
        let Formula::Always(None, body) = g else { panic!("{g:?}") };
        let Formula::Implies(l, r) = *body else { panic!() };
        assert!(matches!(*l, Formula::Rose(_)));
        assert!(matches!(*r, Formula::Eventually(Some(Interval { a: 0.0, b: 0.3 }), _)));
        // Right-associative implication; `and` binds tighter than `or`.
        let h = parse("f > 1 -> f > 2 -> f > 3").unwrap();
        assert!(matches!(&h, Formula::Implies(_, r) if matches!(**r, Formula::Implies(..))));
        let k = parse("f > 1 or f > 2 and f > 3").unwrap();
        assert!(matches!(&k, Formula::Or(_, r) if matches!(**r, Formula::And(..))));
        // Precedence of arithmetic, unary minus, numbers.
        let a = parse("-f * 2 + 3 / 4 >= 2e-3").unwrap();
        assert_eq!(a.default_scale(), 4.0);
        assert_eq!(parse("(f - F_d) < 0.5").unwrap(), parse("f - F_d < 0.5").unwrap());
        assert_eq!(parse("((f > 1))").unwrap(), parse("f > 1").unwrap());
        assert_eq!(parse("t > 0").unwrap().default_scale(), 1.0);
    }

    #[test]
    fn refusals_name_the_column_of_the_first_bad_token() {
        let e = parse("always[1.5, 10] f <").unwrap_err();
        assert_eq!(e.to_string(), "column 20: expected a number or a signal after '<'");
        let e = parse("always[1.5, 10] f < and").unwrap_err();
        assert_eq!(e.column, 21);
        assert!(e.reason.starts_with("expected a number or a signal after '<'"), "{e}");
        let e = parse("abs(force) < 1").unwrap_err();
        assert_eq!(e.column, 5);
        assert!(e.reason.contains("unknown signal 'force'") && e.reason.contains("F_d, pen, v, fhat"), "{e}");
        assert_eq!(parse("f").unwrap_err().to_string(), "column 2: expected a comparison (<, <=, >, >=) after 'f'");
        assert_eq!(parse("always[2, 1] f < 1").unwrap_err().column, 7);
        assert!(parse("always[2, 1] f < 1").unwrap_err().reason.contains("a > b"));
        assert!(parse("always[-1, 1] f < 1").unwrap_err().reason.contains("negative"));
        assert_eq!(parse("f < 1 )").unwrap_err().to_string(), "column 7: unexpected ')' after the formula");
        assert!(parse("f / e < 1").unwrap_err().reason.contains("division by a signal"));
        assert!(parse("f / 0 < 1").unwrap_err().reason.contains("division by zero"));
        assert_eq!(parse("").unwrap_err().column, 1);
        assert_eq!(parse("f < 1 $").unwrap_err().column, 7);
        assert!(parse(&"(".repeat(10_000)).is_err());
        assert!(parse(&format!("{}f > 1", "not ".repeat(100))).unwrap_err().reason.contains("nested"));
        // Many abandoned atom readings of '(' leave no depth behind.
        let many = vec!["(f > 1)"; 80].join(" and ");
        assert!(parse(&many).is_ok(), "{:?}", parse(&many));
        let deep = format!("{}f > 1{}", "(".repeat(70), ")".repeat(70));
        assert!(parse(&deep).unwrap_err().reason.contains("nested"));
        // The furthest error of the two readings of '('.
        assert_eq!(parse("(f > 1 and e <)").unwrap_err().column, 15);
    }
}
