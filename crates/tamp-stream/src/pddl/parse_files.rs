//! Parsers for whole files: domain, problem and `stream.pddl`.

use super::ast::*;
use super::parse_common::*;
use super::sexpr::{read_all, SExpr};
use crate::error::ParseError;

/// Requirement flags the planner understands (others are rejected by the checker).
pub const SUPPORTED_REQUIREMENTS: &[&str] = &[
    ":strips",
    ":typing",
    ":negative-preconditions",
    ":disjunctive-preconditions",
    ":equality",
    ":existential-preconditions",
    ":universal-preconditions",
    ":quantified-preconditions",
    ":conditional-effects",
    ":derived-predicates",
    ":action-costs",
    ":adl",
];

/// Parses a PDDL domain file.
pub fn parse_domain(src: &str) -> Result<Domain, ParseError> {
    let top = read_all(src)?;
    let (name, sections, _) = parse_define(&top, "domain")?;
    let mut d = Domain {
        name,
        ..Domain::default()
    };
    for sec in sections {
        let items = expect_list(sec, "a domain section")?;
        let key = items.first().and_then(SExpr::as_atom).ok_or_else(|| {
            ParseError::new(sec.pos(), "expected a section such as (:predicates ...)")
        })?;
        let rest = &items[1..];
        match key {
            ":requirements" => {
                for r in rest {
                    d.requirements
                        .push((expect_atom(r, "a requirement")?.to_string(), r.pos()));
                }
            }
            ":types" => {
                for t in parse_typed_list(rest, false)? {
                    d.types.push(TypeDecl {
                        name: t.name,
                        parents: t.types,
                        pos: t.pos,
                    });
                }
            }
            ":constants" => d.constants.extend(parse_typed_list(rest, false)?),
            ":predicates" => {
                for p in rest {
                    d.predicates.push(parse_signature(p)?);
                }
            }
            ":functions" => d.functions.extend(parse_function_decls(rest)?),
            ":action" => d.actions.push(parse_action(rest, sec)?),
            ":derived" => {
                if rest.len() != 2 {
                    return Err(ParseError::new(
                        sec.pos(),
                        "(:derived (head ?x ...) body) takes two parts",
                    ));
                }
                d.axioms.push(Axiom {
                    head: parse_signature(&rest[0])?,
                    body: parse_formula(&rest[1])?,
                    pos: sec.pos(),
                });
            }
            ":durative-action" => {
                return Err(ParseError::new(
                    sec.pos(),
                    "durative actions are not supported",
                ))
            }
            other => {
                return Err(ParseError::new(
                    sec.pos(),
                    format!("unknown domain section '{other}'"),
                ))
            }
        }
    }
    Ok(d)
}

/// `(:functions (f ?a) - number (total-cost) - number ...)`.
fn parse_function_decls(items: &[SExpr]) -> Result<Vec<Signature>, ParseError> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < items.len() {
        out.push(parse_signature(&items[i])?);
        i += 1;
        if items.get(i).and_then(SExpr::as_atom) == Some("-") {
            let ty = items
                .get(i + 1)
                .ok_or_else(|| ParseError::new(items[i].pos(), "expected 'number' after '-'"))?;
            if ty.as_atom() != Some("number") {
                return Err(ParseError::new(
                    ty.pos(),
                    "only numeric functions (- number) are supported",
                ));
            }
            i += 2;
        }
    }
    Ok(out)
}

fn parse_action(rest: &[SExpr], sec: &SExpr) -> Result<Action, ParseError> {
    let name = rest
        .first()
        .ok_or_else(|| ParseError::new(sec.pos(), "(:action) needs a name"))?;
    let mut action = Action {
        name: expect_name(name, "an action name")?.to_string(),
        params: Vec::new(),
        precondition: Formula::True,
        effect: Effect::And(Vec::new()),
        pos: sec.pos(),
    };
    let mut seen_effect = false;
    for (key, value, kpos) in keyword_pairs(&rest[1..])? {
        match key {
            ":parameters" => {
                action.params = parse_typed_list(expect_list(value, "a parameter list")?, true)?
            }
            ":precondition" => action.precondition = parse_formula(value)?,
            ":effect" => {
                action.effect = parse_effect(value)?;
                seen_effect = true;
            }
            other => {
                return Err(ParseError::new(
                    kpos,
                    format!("unknown action keyword '{other}'"),
                ))
            }
        }
    }
    if !seen_effect {
        return Err(ParseError::new(
            sec.pos(),
            format!("action '{}' has no :effect", action.name),
        ));
    }
    Ok(action)
}

/// Parses a PDDL problem file.
pub fn parse_problem(src: &str) -> Result<Problem, ParseError> {
    let top = read_all(src)?;
    let (name, sections, define_pos) = parse_define(&top, "problem")?;
    let mut p = Problem {
        name,
        ..Problem::default()
    };
    let mut seen_domain = false;
    let mut seen_goal = false;
    for sec in sections {
        let items = expect_list(sec, "a problem section")?;
        let key = items
            .first()
            .and_then(SExpr::as_atom)
            .ok_or_else(|| ParseError::new(sec.pos(), "expected a section such as (:init ...)"))?;
        let rest = &items[1..];
        match key {
            ":domain" => {
                let [d] = rest else {
                    return Err(ParseError::new(sec.pos(), "(:domain name) takes one name"));
                };
                p.domain = (expect_name(d, "a domain name")?.to_string(), d.pos());
                seen_domain = true;
            }
            ":requirements" => {}
            ":objects" => p.objects.extend(parse_typed_list(rest, false)?),
            ":init" => {
                for item in rest {
                    if let Some(init) = parse_init_item(item)? {
                        p.init.push(init);
                    }
                }
            }
            ":goal" => {
                let [g] = rest else {
                    return Err(ParseError::new(
                        sec.pos(),
                        "(:goal formula) takes one formula",
                    ));
                };
                p.goal = parse_formula(g)?;
                seen_goal = true;
            }
            ":metric" => {
                let [dir, expr] = rest else {
                    return Err(ParseError::new(
                        sec.pos(),
                        "expected (:metric minimize (total-cost))",
                    ));
                };
                if dir.as_atom() != Some("minimize") {
                    return Err(ParseError::new(
                        dir.pos(),
                        "only 'minimize' metrics are supported",
                    ));
                }
                let f = parse_func_term(expr)?;
                if f.name != "total-cost" || !f.args.is_empty() {
                    return Err(ParseError::new(
                        expr.pos(),
                        "only (total-cost) can be the metric",
                    ));
                }
                p.metric = Some(Metric { pos: sec.pos() });
            }
            other => {
                return Err(ParseError::new(
                    sec.pos(),
                    format!("unknown problem section '{other}'"),
                ))
            }
        }
    }
    if !seen_domain {
        return Err(ParseError::new(
            define_pos,
            "the problem has no (:domain name)",
        ));
    }
    if !seen_goal {
        return Err(ParseError::new(
            define_pos,
            "the problem has no (:goal ...)",
        ));
    }
    Ok(p)
}

/// One `:init` entry; negative literals are dropped (the initial state is closed-world).
fn parse_init_item(item: &SExpr) -> Result<Option<InitItem>, ParseError> {
    let items = expect_list(item, "an initial fact")?;
    match items.first().and_then(SExpr::as_atom) {
        Some("=") => {
            if items.len() != 3 {
                return Err(ParseError::new(
                    item.pos(),
                    "expected (= (function args) value)",
                ));
            }
            let f = parse_func_term(&items[1])?;
            let v = parse_number(&items[2])?;
            Ok(Some(InitItem::FuncValue(f, v)))
        }
        Some("not") => Ok(None),
        Some("at") if items.len() == 3 && items[2].as_list().is_some() => Err(ParseError::new(
            item.pos(),
            "timed initial literals are not supported",
        )),
        _ => Ok(Some(InitItem::Atom(parse_atom(item)?))),
    }
}

/// Parses a PDDLStream-style `stream.pddl` file.
pub fn parse_streams(src: &str) -> Result<StreamFile, ParseError> {
    let top = read_all(src)?;
    let (name, sections, _) = parse_define(&top, "stream")?;
    let mut f = StreamFile {
        name,
        ..StreamFile::default()
    };
    for sec in sections {
        let items = expect_list(sec, "a stream declaration")?;
        let key = items.first().and_then(SExpr::as_atom).ok_or_else(|| {
            ParseError::new(
                sec.pos(),
                "expected (:stream ...), (:function ...) or (:predicate ...)",
            )
        })?;
        match key {
            ":stream" => f.streams.push(parse_stream_decl(&items[1..], sec)?),
            ":function" | ":predicate" => {
                let [head, domain] = &items[1..] else {
                    return Err(ParseError::new(
                        sec.pos(),
                        format!("({key} (name ?x ...) domain) takes two parts"),
                    ));
                };
                let head = parse_signature(head)?;
                let domain = parse_atom_conjunction(domain)?;
                if key == ":function" {
                    f.functions.push(StreamFunctionDecl {
                        head,
                        domain,
                        pos: sec.pos(),
                    });
                } else {
                    // An external predicate is a test certifying the atom itself.
                    let certified = vec![Atom {
                        pred: head.name.clone(),
                        args: head
                            .params
                            .iter()
                            .map(|p| Term::Var(p.name.clone()))
                            .collect(),
                        pos: head.pos,
                    }];
                    f.streams.push(StreamDecl {
                        name: head.name,
                        inputs: head.params,
                        domain,
                        outputs: Vec::new(),
                        certified,
                        pos: sec.pos(),
                    });
                }
            }
            ":rule" => return Err(ParseError::new(sec.pos(), "(:rule ...) is not supported")),
            other => {
                return Err(ParseError::new(
                    sec.pos(),
                    format!("unknown stream section '{other}'"),
                ))
            }
        }
    }
    Ok(f)
}

fn parse_stream_decl(rest: &[SExpr], sec: &SExpr) -> Result<StreamDecl, ParseError> {
    let name = rest
        .first()
        .ok_or_else(|| ParseError::new(sec.pos(), "(:stream) needs a name"))?;
    let mut s = StreamDecl {
        name: expect_name(name, "a stream name")?.to_string(),
        inputs: Vec::new(),
        domain: Vec::new(),
        outputs: Vec::new(),
        certified: Vec::new(),
        pos: sec.pos(),
    };
    for (key, value, kpos) in keyword_pairs(&rest[1..])? {
        match key {
            ":inputs" => s.inputs = parse_typed_list(expect_list(value, "an input list")?, true)?,
            ":domain" => s.domain = parse_atom_conjunction(value)?,
            ":outputs" => {
                s.outputs = parse_typed_list(expect_list(value, "an output list")?, true)?
            }
            ":certified" => s.certified = parse_atom_conjunction(value)?,
            ":fluents" => {
                return Err(ParseError::new(
                    kpos,
                    "fluent stream inputs (:fluents) are not supported",
                ))
            }
            other => {
                return Err(ParseError::new(
                    kpos,
                    format!("unknown stream keyword '{other}'"),
                ))
            }
        }
    }
    Ok(s)
}
