//! Parsing pieces shared by domain, problem and stream files: typed lists, terms, atoms,
//! goal descriptions and effects.

use super::ast::*;
use super::sexpr::{Pos, SExpr};
use crate::error::ParseError;

/// Shorthand for parser results.
pub type PResult<T> = Result<T, ParseError>;

/// Fails unless `e` is a list; returns its items.
pub fn expect_list<'a>(e: &'a SExpr, what: &str) -> PResult<&'a [SExpr]> {
    e.as_list()
        .ok_or_else(|| ParseError::new(e.pos(), format!("expected {what}, found {}", e.describe())))
}

/// Fails unless `e` is an atom; returns its text.
pub fn expect_atom<'a>(e: &'a SExpr, what: &str) -> PResult<&'a str> {
    e.as_atom()
        .ok_or_else(|| ParseError::new(e.pos(), format!("expected {what}, found {}", e.describe())))
}

/// Fails unless `e` is a plain name (not a variable, keyword or parenthesis).
pub fn expect_name<'a>(e: &'a SExpr, what: &str) -> PResult<&'a str> {
    let text = expect_atom(e, what)?;
    if text.starts_with('?') || text.starts_with(':') || text == "-" {
        return Err(ParseError::new(
            e.pos(),
            format!("expected {what}, found '{text}'"),
        ));
    }
    Ok(text)
}

/// Parses `(define (<kind> name) ...)` and returns the name and the remaining sections.
pub fn parse_define<'a>(src: &'a [SExpr], kind: &str) -> PResult<(String, &'a [SExpr], Pos)> {
    let Some(first) = src.first() else {
        return Err(ParseError::new(
            Pos { line: 1, col: 1 },
            format!("empty file: expected (define ({kind} <name>) ...)"),
        ));
    };
    if let Some(extra) = src.get(1) {
        return Err(ParseError::new(
            extra.pos(),
            "unexpected text after the (define ...) form",
        ));
    }
    let items = expect_list(first, "(define ...)")?;
    match items.first().and_then(SExpr::as_atom) {
        Some("define") => {}
        _ => return Err(ParseError::new(first.pos(), "expected (define ...)")),
    }
    let header = items.get(1).ok_or_else(|| {
        ParseError::new(
            first.pos(),
            format!("expected ({kind} <name>) after define"),
        )
    })?;
    let h = expect_list(header, &format!("({kind} <name>)"))?;
    match (h.first().and_then(SExpr::as_atom), h.len()) {
        (Some(k), 2) if k == kind => {}
        _ => {
            return Err(ParseError::new(
                header.pos(),
                format!("expected ({kind} <name>), found {}", header.describe()),
            ))
        }
    }
    let name = expect_name(&h[1], &format!("{kind} name"))?.to_string();
    Ok((name, &items[2..], first.pos()))
}

/// Parses a typed list: `a b - t c - (either t1 t2) d` (untyped names get `object`).
/// `vars` says whether the names must be variables (`?x`) or must not be.
pub fn parse_typed_list(items: &[SExpr], vars: bool) -> PResult<Vec<TypedName>> {
    let mut out = Vec::new();
    let mut pending: Vec<(String, Pos)> = Vec::new();
    let mut i = 0;
    while i < items.len() {
        let e = &items[i];
        let text = expect_atom(e, if vars { "a variable" } else { "a name" })?;
        if text == "-" {
            if pending.is_empty() {
                return Err(ParseError::new(
                    e.pos(),
                    "'-' must follow at least one name",
                ));
            }
            let ty = items
                .get(i + 1)
                .ok_or_else(|| ParseError::new(e.pos(), "expected a type after '-'"))?;
            let types = parse_type_ref(ty)?;
            for (name, pos) in pending.drain(..) {
                out.push(TypedName {
                    name,
                    types: types.clone(),
                    pos,
                });
            }
            i += 2;
            continue;
        }
        if vars && !text.starts_with('?') {
            return Err(ParseError::new(
                e.pos(),
                format!("expected a variable (?name), found '{text}'"),
            ));
        }
        if !vars && (text.starts_with('?') || text.starts_with(':')) {
            return Err(ParseError::new(
                e.pos(),
                format!("expected a name, found '{text}'"),
            ));
        }
        pending.push((text.to_string(), e.pos()));
        i += 1;
    }
    for (name, pos) in pending {
        out.push(TypedName {
            name,
            types: vec!["object".to_string()],
            pos,
        });
    }
    Ok(out)
}

/// Parses a type after `-`: a name or `(either t1 t2 ...)`.
fn parse_type_ref(e: &SExpr) -> PResult<Vec<String>> {
    match e {
        SExpr::Atom { .. } => Ok(vec![expect_name(e, "a type name")?.to_string()]),
        SExpr::List { items, pos } => {
            if items.first().and_then(SExpr::as_atom) != Some("either") || items.len() < 2 {
                return Err(ParseError::new(
                    *pos,
                    "expected a type name or (either <type>...)",
                ));
            }
            items[1..]
                .iter()
                .map(|t| expect_name(t, "a type name").map(str::to_string))
                .collect()
        }
    }
}

/// Parses a term (variable or constant).
pub fn parse_term(e: &SExpr) -> PResult<Term> {
    let text = e.as_atom().ok_or_else(|| {
        ParseError::new(
            e.pos(),
            "nested function terms are not supported as arguments",
        )
    })?;
    if text.starts_with(':') || text == "-" {
        return Err(ParseError::new(
            e.pos(),
            format!("expected a term, found '{text}'"),
        ));
    }
    Ok(if text.starts_with('?') {
        Term::Var(text.to_string())
    } else {
        Term::Const(text.to_string())
    })
}

/// Parses `(pred t1 t2 ...)`.
pub fn parse_atom(e: &SExpr) -> PResult<Atom> {
    let items = expect_list(e, "an atom (predicate ...)")?;
    let head = items
        .first()
        .ok_or_else(|| ParseError::new(e.pos(), "empty list where an atom was expected"))?;
    let pred = expect_name(head, "a predicate name")?.to_string();
    let args = items[1..].iter().map(parse_term).collect::<PResult<_>>()?;
    Ok(Atom {
        pred,
        args,
        pos: e.pos(),
    })
}

/// Parses `(fname t1 ...)` as a function term.
pub fn parse_func_term(e: &SExpr) -> PResult<FuncTerm> {
    let a = parse_atom(e)?;
    Ok(FuncTerm {
        name: a.pred,
        args: a.args,
        pos: a.pos,
    })
}

/// Parses a signature `(name ?a - t ?b)`.
pub fn parse_signature(e: &SExpr) -> PResult<Signature> {
    let items = expect_list(e, "a declaration (name ?param ...)")?;
    let head = items
        .first()
        .ok_or_else(|| ParseError::new(e.pos(), "empty declaration"))?;
    Ok(Signature {
        name: expect_name(head, "a name")?.to_string(),
        params: parse_typed_list(&items[1..], true)?,
        pos: e.pos(),
    })
}

fn one_arg<'a>(items: &'a [SExpr], pos: Pos, op: &str) -> PResult<&'a SExpr> {
    if items.len() != 2 {
        return Err(ParseError::new(
            pos,
            format!("({op} ...) takes exactly one argument"),
        ));
    }
    Ok(&items[1])
}

/// Parses a goal description.
pub fn parse_formula(e: &SExpr) -> PResult<Formula> {
    let items = expect_list(e, "a formula")?;
    let pos = e.pos();
    let Some(head) = items.first() else {
        return Ok(Formula::True);
    };
    let Some(op) = head.as_atom() else {
        return Err(ParseError::new(
            head.pos(),
            "expected an operator or predicate name",
        ));
    };
    match op {
        "and" => Ok(Formula::And(
            items[1..]
                .iter()
                .map(parse_formula)
                .collect::<PResult<_>>()?,
        )),
        "or" => Ok(Formula::Or(
            items[1..]
                .iter()
                .map(parse_formula)
                .collect::<PResult<_>>()?,
        )),
        "not" => Ok(Formula::Not(Box::new(parse_formula(one_arg(
            items, pos, "not",
        )?)?))),
        "imply" => {
            if items.len() != 3 {
                return Err(ParseError::new(
                    pos,
                    "(imply a b) takes exactly two arguments",
                ));
            }
            Ok(Formula::Imply(
                Box::new(parse_formula(&items[1])?),
                Box::new(parse_formula(&items[2])?),
            ))
        }
        "exists" | "forall" => {
            if items.len() != 3 {
                return Err(ParseError::new(
                    pos,
                    format!("({op} (vars) formula) takes two arguments"),
                ));
            }
            let vars = parse_typed_list(expect_list(&items[1], "a variable list")?, true)?;
            let body = Box::new(parse_formula(&items[2])?);
            Ok(if op == "exists" {
                Formula::Exists(vars, body)
            } else {
                Formula::Forall(vars, body)
            })
        }
        "=" => {
            if items.len() != 3 {
                return Err(ParseError::new(pos, "(= a b) takes exactly two arguments"));
            }
            Ok(Formula::Eq(
                parse_term(&items[1])?,
                parse_term(&items[2])?,
                pos,
            ))
        }
        "<" | ">" | "<=" | ">=" => Err(ParseError::new(
            pos,
            format!("numeric comparison '{op}' is not supported (only action costs are numeric)"),
        )),
        "preference" => Err(ParseError::new(pos, "preferences are not supported")),
        _ => Ok(Formula::Atom(parse_atom(e)?)),
    }
}

/// Parses an effect.
pub fn parse_effect(e: &SExpr) -> PResult<Effect> {
    let items = expect_list(e, "an effect")?;
    let pos = e.pos();
    let Some(head) = items.first() else {
        return Ok(Effect::And(Vec::new()));
    };
    let Some(op) = head.as_atom() else {
        return Err(ParseError::new(
            head.pos(),
            "expected an effect operator or predicate name",
        ));
    };
    match op {
        "and" => Ok(Effect::And(
            items[1..]
                .iter()
                .map(parse_effect)
                .collect::<PResult<_>>()?,
        )),
        "not" => {
            let inner = one_arg(items, pos, "not")?;
            Ok(Effect::Del(parse_atom(inner)?))
        }
        "when" => {
            if items.len() != 3 {
                return Err(ParseError::new(
                    pos,
                    "(when condition effect) takes two arguments",
                ));
            }
            Ok(Effect::When(
                parse_formula(&items[1])?,
                Box::new(parse_effect(&items[2])?),
            ))
        }
        "forall" => {
            if items.len() != 3 {
                return Err(ParseError::new(
                    pos,
                    "(forall (vars) effect) takes two arguments",
                ));
            }
            let vars = parse_typed_list(expect_list(&items[1], "a variable list")?, true)?;
            Ok(Effect::Forall(vars, Box::new(parse_effect(&items[2])?)))
        }
        "increase" => {
            if items.len() != 3 {
                return Err(ParseError::new(
                    pos,
                    "(increase (total-cost) amount) takes two arguments",
                ));
            }
            let target = parse_func_term(&items[1])?;
            if target.name != "total-cost" || !target.args.is_empty() {
                return Err(ParseError::new(
                    items[1].pos(),
                    format!("only (total-cost) may be increased, not '{}'", target.name),
                ));
            }
            Ok(Effect::IncreaseCost(parse_num_expr(&items[2])?, pos))
        }
        "decrease" | "assign" | "scale-up" | "scale-down" => Err(ParseError::new(
            pos,
            format!("numeric effect '{op}' is not supported (only (increase (total-cost) ...))"),
        )),
        "=" | "or" | "exists" | "imply" => Err(ParseError::new(
            pos,
            format!("'{op}' is not allowed in an effect"),
        )),
        _ => Ok(Effect::Add(parse_atom(e)?)),
    }
}

/// Parses a number.
pub fn parse_number(e: &SExpr) -> PResult<f64> {
    let text = expect_atom(e, "a number")?;
    let v: f64 = text
        .parse()
        .map_err(|_| ParseError::new(e.pos(), format!("expected a number, found '{text}'")))?;
    if !v.is_finite() {
        return Err(ParseError::new(
            e.pos(),
            format!("number '{text}' is not finite"),
        ));
    }
    Ok(v)
}

/// Parses the amount of a cost increase: a number or a function term.
fn parse_num_expr(e: &SExpr) -> PResult<NumExpr> {
    match e {
        SExpr::Atom { .. } => Ok(NumExpr::Const(parse_number(e)?)),
        SExpr::List { items, .. } => {
            if let Some(op @ ("+" | "-" | "*" | "/")) = items.first().and_then(SExpr::as_atom) {
                return Err(ParseError::new(
                    e.pos(),
                    format!("arithmetic '{op}' in costs is not supported; use a constant or a function term"),
                ));
            }
            Ok(NumExpr::Func(parse_func_term(e)?))
        }
    }
}

/// Splits a `:key value :key value` list into pairs, failing on a key without a value.
pub fn keyword_pairs(items: &[SExpr]) -> PResult<Vec<(&str, &SExpr, Pos)>> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < items.len() {
        let key = expect_atom(&items[i], "a :keyword")?;
        if !key.starts_with(':') {
            return Err(ParseError::new(
                items[i].pos(),
                format!("expected a :keyword, found '{key}'"),
            ));
        }
        let value = items
            .get(i + 1)
            .ok_or_else(|| ParseError::new(items[i].pos(), format!("'{key}' has no value")))?;
        out.push((key, value, items[i].pos()));
        i += 2;
    }
    Ok(out)
}

/// Parses a conjunction of atoms (`(and a b)`, a single atom, or `()`), as stream domains are.
pub fn parse_atom_conjunction(e: &SExpr) -> PResult<Vec<Atom>> {
    match parse_formula(e)? {
        Formula::True => Ok(Vec::new()),
        Formula::Atom(a) => Ok(vec![a]),
        Formula::And(parts) => parts
            .into_iter()
            .map(|p| match p {
                Formula::Atom(a) => Ok(a),
                _ => Err(ParseError::new(
                    e.pos(),
                    "only a conjunction of atoms is allowed here",
                )),
            })
            .collect(),
        _ => Err(ParseError::new(
            e.pos(),
            "only a conjunction of atoms is allowed here",
        )),
    }
}
