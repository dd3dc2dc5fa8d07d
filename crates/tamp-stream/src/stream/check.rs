//! Checks a stream file against the domain: declared predicates with the right arities,
//! variables in scope, certified predicates static and actually used.

use crate::error::ModelError;
use crate::model::{DomainModel, PredKind, TypeId, Universe};
use crate::normalize::{LAtom, LTerm};
use crate::pddl::ast::{Atom, Effect, Formula, StreamDecl, StreamFile, Term};

/// A checked stream declaration.
#[derive(Clone, Debug)]
pub struct StreamInfo {
    /// The declaration.
    pub decl: StreamDecl,
    /// Domain atoms; variables `0..n_inputs` are the inputs, then the outputs.
    pub domain: Vec<LAtom>,
    /// Certified atoms over inputs and outputs.
    pub certified: Vec<LAtom>,
    /// Types of inputs then outputs.
    pub var_types: Vec<Vec<TypeId>>,
    /// Number of inputs.
    pub n_inputs: usize,
    /// A test whose certified predicate occurs negated (directly, or positively inside a
    /// derived predicate that occurs negated): it is evaluated before every search on all
    /// real inputs, since negation as failure needs the complete set of facts.
    pub eager: bool,
    /// Whether the optimistic assumption for this stream is success. False for tests whose
    /// certified predicate is only ever used with negative effective polarity (such as a
    /// collision test under `not unsafe`): assuming they hold would be pessimistic.
    pub optimistic_success: bool,
}

impl StreamInfo {
    /// Whether the stream has no outputs.
    pub fn is_test(&self) -> bool {
        self.var_types.len() == self.n_inputs
    }
}

/// A checked cost function declaration.
#[derive(Clone, Debug)]
pub struct FunctionInfo {
    /// Function name.
    pub name: String,
    /// Domain atoms over the parameters.
    pub domain: Vec<LAtom>,
    /// Parameter types.
    pub var_types: Vec<Vec<TypeId>>,
}

fn to_latom(
    dm: &DomainModel,
    universe: &Universe,
    a: &Atom,
    vars: &[String],
    stream: &str,
) -> Result<LAtom, ModelError> {
    let pred = dm
        .pred(&a.pred)
        .ok_or_else(|| ModelError::UndefinedPredicate {
            name: a.pred.clone(),
            pos: a.pos,
        })?;
    let expected = dm.preds[pred as usize].params.len();
    if expected != a.args.len() {
        return Err(ModelError::ArityMismatch {
            name: a.pred.clone(),
            expected,
            got: a.args.len(),
            pos: a.pos,
        });
    }
    let args = a
        .args
        .iter()
        .map(|t| match t {
            Term::Var(v) => vars
                .iter()
                .position(|x| x == v)
                .map(|i| LTerm::Var(i as u32))
                .ok_or_else(|| ModelError::UnboundVariable {
                    name: format!("{v} (in stream '{stream}')"),
                    pos: a.pos,
                }),
            Term::Const(c) => {
                universe
                    .get(c)
                    .map(LTerm::Obj)
                    .ok_or_else(|| ModelError::UndefinedObject {
                        name: c.clone(),
                        pos: a.pos,
                    })
            }
        })
        .collect::<Result<_, _>>()?;
    Ok(LAtom { pred, args })
}

/// Occurrences of predicates in `f` with their polarity (true = positive).
fn occurrences<'f>(f: &'f Formula, pos: bool, out: &mut Vec<(&'f str, bool)>) {
    match f {
        Formula::Atom(a) => out.push((a.pred.as_str(), pos)),
        Formula::Not(g) => occurrences(g, !pos, out),
        Formula::And(gs) | Formula::Or(gs) => gs.iter().for_each(|g| occurrences(g, pos, out)),
        Formula::Imply(a, b) => {
            occurrences(a, !pos, out);
            occurrences(b, pos, out);
        }
        Formula::Exists(_, g) | Formula::Forall(_, g) => occurrences(g, pos, out),
        Formula::True | Formula::Eq(..) => {}
    }
}

fn effect_conditions<'f>(e: &'f Effect, out: &mut Vec<(&'f str, bool)>) {
    match e {
        Effect::When(c, e) => {
            occurrences(c, true, out);
            effect_conditions(e, out);
        }
        Effect::And(es) => es.iter().for_each(|e| effect_conditions(e, out)),
        Effect::Forall(_, e) => effect_conditions(e, out),
        Effect::Add(_) | Effect::Del(_) | Effect::IncreaseCost(..) => {}
    }
}

/// Effective polarity of every predicate, `(used positively, used negatively)`: occurrences in
/// preconditions, effect conditions, the goal and stream domains count as written; an
/// occurrence inside an axiom body counts with the polarity of the derived predicate's own uses
/// (flipped under negation).
pub fn effective_polarity(
    dm: &DomainModel,
    goal: &Formula,
    file: &StreamFile,
) -> Vec<(bool, bool)> {
    let mut pol = vec![(false, false); dm.preds.len()];
    let mut direct = Vec::new();
    for a in &dm.ast.actions {
        occurrences(&a.precondition, true, &mut direct);
        effect_conditions(&a.effect, &mut direct);
    }
    occurrences(goal, true, &mut direct);
    for s in &file.streams {
        direct.extend(s.domain.iter().map(|a| (a.pred.as_str(), true)));
    }
    for (name, positive) in direct {
        if let Some(p) = dm.pred(name) {
            let e = &mut pol[p as usize];
            if positive {
                e.0 = true;
            } else {
                e.1 = true;
            }
        }
    }
    let mut in_axioms = Vec::new();
    for ax in &dm.ast.axioms {
        let mut occ = Vec::new();
        occurrences(&ax.body, true, &mut occ);
        let head = dm.pred(&ax.head.name);
        for (name, positive) in occ {
            if let (Some(h), Some(p)) = (head, dm.pred(name)) {
                in_axioms.push((h, p, positive));
            }
        }
    }
    loop {
        let mut changed = false;
        for &(h, p, positive) in &in_axioms {
            let (hp, hn) = pol[h as usize];
            let add_pos = (hp && positive) || (hn && !positive);
            let add_neg = (hp && !positive) || (hn && positive);
            let e = &mut pol[p as usize];
            if (add_pos && !e.0) || (add_neg && !e.1) {
                e.0 |= add_pos;
                e.1 |= add_neg;
                changed = true;
            }
        }
        if !changed {
            return pol;
        }
    }
}

/// Checks `file` against the domain; `goal` is the problem's goal.
pub fn check_streams(
    dm: &DomainModel,
    universe: &Universe,
    file: &StreamFile,
    goal: &Formula,
) -> Result<(Vec<StreamInfo>, Vec<FunctionInfo>), ModelError> {
    let polarity = effective_polarity(dm, goal, file);
    let mut goal_occ = Vec::new();
    occurrences(goal, true, &mut goal_occ);
    let goal_preds: Vec<u32> = goal_occ.iter().filter_map(|(n, _)| dm.pred(n)).collect();
    let mut out = Vec::new();
    let mut domain_preds: Vec<u32> = Vec::new();
    for (i, s) in file.streams.iter().enumerate() {
        if file.streams[..i].iter().any(|t| t.name == s.name) {
            return Err(ModelError::Duplicate {
                what: "stream",
                name: s.name.clone(),
                pos: s.pos,
            });
        }
        let mut vars: Vec<String> = Vec::new();
        let mut var_types = Vec::new();
        for v in s.inputs.iter().chain(&s.outputs) {
            if vars.contains(&v.name) {
                return Err(ModelError::Duplicate {
                    what: "stream variable",
                    name: v.name.clone(),
                    pos: v.pos,
                });
            }
            vars.push(v.name.clone());
            var_types.push(dm.types.resolve(&v.types, v.pos)?);
        }
        let n_inputs = s.inputs.len();
        let domain = s
            .domain
            .iter()
            .map(|a| to_latom(dm, universe, a, &vars[..n_inputs], &s.name))
            .collect::<Result<Vec<_>, _>>()?;
        for (k, input) in s.inputs.iter().enumerate() {
            let used = domain
                .iter()
                .any(|a| a.args.contains(&LTerm::Var(k as u32)));
            if !used {
                return Err(ModelError::UnboundVariable {
                    name: format!(
                        "{} (stream '{}' input not constrained by :domain)",
                        input.name, s.name
                    ),
                    pos: input.pos,
                });
            }
        }
        let certified = s
            .certified
            .iter()
            .map(|a| to_latom(dm, universe, a, &vars, &s.name))
            .collect::<Result<Vec<_>, _>>()?;
        domain_preds.extend(domain.iter().map(|a| a.pred));
        out.push(StreamInfo {
            decl: s.clone(),
            domain,
            certified,
            var_types,
            n_inputs,
            eager: false,
            optimistic_success: true,
        });
    }
    for (info, s) in out.iter_mut().zip(&file.streams) {
        for (a, ast) in info.certified.iter().zip(&s.certified) {
            let p = &dm.preds[a.pred as usize];
            match p.kind {
                PredKind::Fluent => {
                    return Err(ModelError::CertifiedFluent {
                        stream: s.name.clone(),
                        predicate: p.name.clone(),
                        pos: ast.pos,
                    })
                }
                PredKind::Derived => {
                    return Err(ModelError::DerivedMisused {
                        name: p.name.clone(),
                        place: "certified by a stream",
                        pos: ast.pos,
                    })
                }
                PredKind::Static => {}
            }
            let used = p.read || domain_preds.contains(&a.pred) || goal_preds.contains(&a.pred);
            if !used {
                return Err(ModelError::UnusedCertified {
                    stream: s.name.clone(),
                    predicate: p.name.clone(),
                    pos: s.pos,
                });
            }
            let (pos_use, neg_use) = polarity[a.pred as usize];
            if info.is_test() && (p.negated || neg_use) {
                info.eager = true;
            }
            if info.is_test() && neg_use && !pos_use {
                info.optimistic_success = false;
            }
        }
    }
    let mut functions = Vec::new();
    for f in &file.functions {
        if dm.func(&f.head.name).is_none() {
            return Err(ModelError::UndefinedFunction {
                name: f.head.name.clone(),
                pos: f.pos,
            });
        }
        let vars: Vec<String> = f.head.params.iter().map(|p| p.name.clone()).collect();
        let var_types = f
            .head
            .params
            .iter()
            .map(|p| dm.types.resolve(&p.types, p.pos))
            .collect::<Result<_, _>>()?;
        let domain = f
            .domain
            .iter()
            .map(|a| to_latom(dm, universe, a, &vars, &f.head.name))
            .collect::<Result<_, _>>()?;
        functions.push(FunctionInfo {
            name: f.head.name.clone(),
            domain,
            var_types,
        });
    }
    Ok((out, functions))
}
