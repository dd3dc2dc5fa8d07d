//! Compiles the ADL constructs away: implications, negations pushed to the literals (negation
//! normal form), universal preconditions expanded over the objects, existential variables made
//! into extra schema variables, and disjunctions split into one schema per DNF clause.
//! Conditional and universally quantified effects are kept (they are grounded later).

use crate::error::ModelError;
use crate::model::{DomainModel, FuncId, ObjId, PredId, TypeId, Universe};
use crate::pddl::ast::{self, Effect, Formula, NumExpr, Term, TypedName};
use crate::pddl::Pos;

/// Most DNF clauses one formula may compile into.
pub const MAX_CLAUSES: usize = 4096;
/// Most copies a universal quantifier may expand into.
pub const MAX_EXPANSION: usize = 100_000;

/// A term of a lifted atom: a schema variable or an object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LTerm {
    /// Index into the schema's variables.
    Var(u32),
    /// A fixed object.
    Obj(ObjId),
}

/// A lifted atom.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct LAtom {
    /// Predicate.
    pub pred: PredId,
    /// Arguments.
    pub args: Vec<LTerm>,
}

/// A lifted literal.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct LLit {
    /// The atom.
    pub atom: LAtom,
    /// False for a negated atom.
    pub positive: bool,
}

/// A conjunction of literals and (in)equalities: one DNF clause.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Conj {
    /// Literals.
    pub lits: Vec<LLit>,
    /// `(a, b, true)` is `a = b`; `(a, b, false)` is `a != b`.
    pub eqs: Vec<(LTerm, LTerm, bool)>,
}

/// One (possibly conditional, possibly quantified) effect of a schema.
#[derive(Clone, Debug, PartialEq)]
pub struct LEffect {
    /// Variables quantified by this effect alone (`forall` or existential in the condition).
    pub locals: Vec<u32>,
    /// Condition, evaluated in the state before the action.
    pub cond: Conj,
    /// Atoms made true.
    pub add: Vec<LAtom>,
    /// Atoms made false.
    pub del: Vec<LAtom>,
}

/// One summand of an action's cost.
#[derive(Clone, Debug, PartialEq)]
pub enum CostTerm {
    /// A constant.
    Const(f64),
    /// A function value (static or stream-computed).
    Func(FuncId, Vec<LTerm>),
}

/// An action (one DNF clause of its precondition) ready for grounding.
#[derive(Clone, Debug)]
pub struct Schema {
    /// Index of the action in the domain.
    pub action: usize,
    /// Types of all variables: the action's parameters first, then existential and local ones.
    pub var_types: Vec<Vec<TypeId>>,
    /// Number of action parameters (printed in plans).
    pub n_params: usize,
    /// Precondition clause.
    pub pre: Conj,
    /// Effects.
    pub effects: Vec<LEffect>,
    /// Cost summands.
    pub cost: Vec<CostTerm>,
}

/// A derived-predicate rule (one DNF clause of an axiom body).
#[derive(Clone, Debug)]
pub struct Rule {
    /// Head; its arguments are variables `0..arity`.
    pub head: LAtom,
    /// Types of all variables: head parameters first.
    pub var_types: Vec<Vec<TypeId>>,
    /// Body clause.
    pub body: Conj,
}

/// The normalised task.
#[derive(Clone, Debug)]
pub struct NormalTask {
    /// Action schemas.
    pub schemas: Vec<Schema>,
    /// Derived-predicate rules.
    pub rules: Vec<Rule>,
    /// The goal as DNF clauses (variables of a clause are existential; types in `goal_vars`).
    pub goal: Vec<Conj>,
    /// Types of the goal's existential variables.
    pub goal_vars: Vec<Vec<TypeId>>,
    /// Auxiliary derived predicates introduced for universal quantifiers (their rules are in
    /// `rules`); their ids follow the domain's predicates and the goal predicate.
    pub n_aux: usize,
}

/// Auxiliary derived predicates being created: `forall v: g` becomes `not aux(free)` with the
/// rule `aux(free) <- exists v: not g` (the compilation of Fast Downward's translator), which
/// avoids the exponential DNF of a universal quantifier over a disjunction.
#[derive(Debug, Default)]
struct AuxCtx {
    first: PredId,
    count: u32,
    rules: Vec<Rule>,
}

/// The variable names occurring in a formula.
fn formula_vars(f: &Formula, out: &mut Vec<String>) {
    let mut push = |t: &Term| {
        if let Term::Var(v) = t {
            if !out.contains(v) {
                out.push(v.clone());
            }
        }
    };
    match f {
        Formula::True => {}
        Formula::Atom(a) => a.args.iter().for_each(&mut push),
        Formula::Eq(a, b, _) => {
            push(a);
            push(b);
        }
        Formula::Not(g) => formula_vars(g, out),
        Formula::And(gs) | Formula::Or(gs) => gs.iter().for_each(|g| formula_vars(g, out)),
        Formula::Imply(a, b) => {
            formula_vars(a, out);
            formula_vars(b, out);
        }
        Formula::Exists(_, g) | Formula::Forall(_, g) => formula_vars(g, out),
    }
}

/// Negation normal form with variables resolved.
#[derive(Clone, Debug)]
enum Nnf {
    And(Vec<Nnf>),
    Or(Vec<Nnf>),
    Lit(LLit),
    Eq(LTerm, LTerm, bool),
}

struct Converter<'a> {
    dm: &'a DomainModel,
    universe: &'a Universe,
    vars: Vec<Vec<TypeId>>,
    env: Vec<(String, LTerm)>,
    name: String,
    pos: Pos,
    expansion: usize,
    /// When set, universal quantifiers become auxiliary derived predicates instead of being
    /// expanded over the objects.
    aux: Option<&'a std::cell::RefCell<AuxCtx>>,
}

impl<'a> Converter<'a> {
    fn new(dm: &'a DomainModel, universe: &'a Universe, name: &str, pos: Pos) -> Self {
        Converter {
            dm,
            universe,
            vars: Vec::new(),
            env: Vec::new(),
            name: name.to_string(),
            pos,
            expansion: 0,
            aux: None,
        }
    }

    fn too_large(&self) -> ModelError {
        ModelError::TooLarge {
            name: self.name.clone(),
            limit: MAX_EXPANSION,
            pos: self.pos,
        }
    }

    fn bind_params(&mut self, params: &[TypedName]) -> Result<Vec<u32>, ModelError> {
        params.iter().map(|p| self.new_var(p)).collect()
    }

    fn new_var(&mut self, p: &TypedName) -> Result<u32, ModelError> {
        let ts = self.dm.types.resolve(&p.types, p.pos)?;
        let id = self.vars.len() as u32;
        self.vars.push(ts);
        self.env.push((p.name.clone(), LTerm::Var(id)));
        Ok(id)
    }

    fn term(&self, t: &Term, pos: Pos) -> Result<LTerm, ModelError> {
        match t {
            Term::Var(v) => self
                .env
                .iter()
                .rev()
                .find(|(n, _)| n == v)
                .map(|(_, t)| *t)
                .ok_or_else(|| ModelError::UnboundVariable {
                    name: v.clone(),
                    pos,
                }),
            Term::Const(c) => {
                self.universe
                    .get(c)
                    .map(LTerm::Obj)
                    .ok_or_else(|| ModelError::UndefinedObject {
                        name: c.clone(),
                        pos,
                    })
            }
        }
    }

    fn atom(&self, a: &ast::Atom) -> Result<LAtom, ModelError> {
        let pred = self
            .dm
            .pred(&a.pred)
            .ok_or_else(|| ModelError::UndefinedPredicate {
                name: a.pred.clone(),
                pos: a.pos,
            })?;
        let args = a
            .args
            .iter()
            .map(|t| self.term(t, a.pos))
            .collect::<Result<_, _>>()?;
        Ok(LAtom { pred, args })
    }

    /// Converts to NNF; `positive` is the polarity of the context.
    fn nnf(&mut self, f: &Formula, positive: bool) -> Result<Nnf, ModelError> {
        Ok(match f {
            Formula::True => {
                if positive {
                    Nnf::And(Vec::new())
                } else {
                    Nnf::Or(Vec::new())
                }
            }
            Formula::Atom(a) => Nnf::Lit(LLit {
                atom: self.atom(a)?,
                positive,
            }),
            Formula::Eq(a, b, pos) => Nnf::Eq(self.term(a, *pos)?, self.term(b, *pos)?, positive),
            Formula::Not(g) => self.nnf(g, !positive)?,
            Formula::And(gs) | Formula::Or(gs) => {
                let parts = gs
                    .iter()
                    .map(|g| self.nnf(g, positive))
                    .collect::<Result<Vec<_>, _>>()?;
                let is_and = matches!(f, Formula::And(_)) == positive;
                if is_and {
                    Nnf::And(parts)
                } else {
                    Nnf::Or(parts)
                }
            }
            Formula::Imply(a, b) => {
                let na = self.nnf(a, !positive)?;
                let nb = self.nnf(b, positive)?;
                if positive {
                    Nnf::Or(vec![na, nb])
                } else {
                    Nnf::And(vec![na, nb])
                }
            }
            Formula::Exists(vars, g) | Formula::Forall(vars, g) => {
                let existential = matches!(f, Formula::Exists(..)) == positive;
                if existential {
                    let n = self.env.len();
                    for v in vars {
                        self.new_var(v)?;
                    }
                    let r = self.nnf(g, positive)?;
                    self.env.truncate(n);
                    r
                } else if let Some(aux) = self.aux {
                    self.forall_as_axiom(vars, g, positive, aux)?
                } else {
                    self.expand_forall(vars, g, positive)?
                }
            }
        })
    }

    /// `forall vars: [g]^positive` as `not aux(free)` with `aux(free) <- exists vars:
    /// [g]^(not positive)`, where `free` are the variables of the enclosing scope that `g` uses.
    fn forall_as_axiom(
        &mut self,
        vars: &[TypedName],
        g: &Formula,
        positive: bool,
        aux: &'a std::cell::RefCell<AuxCtx>,
    ) -> Result<Nnf, ModelError> {
        let mut names = Vec::new();
        formula_vars(g, &mut names);
        let mut sub = Converter::new(self.dm, self.universe, &self.name, self.pos);
        sub.aux = Some(aux);
        let mut head_args = Vec::new();
        for n in names {
            if vars.iter().any(|v| v.name == n) {
                continue;
            }
            // A name unbound here is reported by the body's conversion.
            let Some(&(_, t)) = self.env.iter().rev().find(|(m, _)| *m == n) else {
                continue;
            };
            match t {
                LTerm::Var(i) => {
                    let k = sub.vars.len() as u32;
                    sub.vars.push(self.vars[i as usize].clone());
                    sub.env.push((n, LTerm::Var(k)));
                    head_args.push(LTerm::Var(i));
                }
                LTerm::Obj(o) => sub.env.push((n, LTerm::Obj(o))),
            }
        }
        let arity = head_args.len() as u32;
        for v in vars {
            sub.new_var(v)?;
        }
        let body = sub.nnf(g, !positive)?;
        let clauses = sub.dnf(&body)?;
        let mut ctx = aux.borrow_mut();
        let pred = ctx.first + ctx.count;
        ctx.count += 1;
        for c in clauses {
            ctx.rules.push(Rule {
                head: LAtom {
                    pred,
                    args: (0..arity).map(LTerm::Var).collect(),
                },
                var_types: sub.vars.clone(),
                body: c,
            });
        }
        Ok(Nnf::Lit(LLit {
            atom: LAtom {
                pred,
                args: head_args,
            },
            positive: false,
        }))
    }

    /// Expands a universal quantifier into a conjunction over all objects of the types.
    fn expand_forall(
        &mut self,
        vars: &[TypedName],
        g: &Formula,
        positive: bool,
    ) -> Result<Nnf, ModelError> {
        let mut domains = Vec::new();
        for v in vars {
            let ts = self.dm.types.resolve(&v.types, v.pos)?;
            domains.push(self.universe.of_types(&ts));
        }
        let mut parts = Vec::new();
        let mut idx = vec![0usize; vars.len()];
        if domains.iter().any(Vec::is_empty) {
            return Ok(Nnf::And(Vec::new()));
        }
        loop {
            self.expansion += 1;
            if self.expansion > MAX_EXPANSION {
                return Err(self.too_large());
            }
            let n = self.env.len();
            for (v, (d, &i)) in vars.iter().zip(domains.iter().zip(&idx)) {
                self.env.push((v.name.clone(), LTerm::Obj(d[i])));
            }
            parts.push(self.nnf(g, positive)?);
            self.env.truncate(n);
            // Advance the mixed-radix counter.
            let mut k = 0;
            loop {
                if k == idx.len() {
                    return Ok(Nnf::And(parts));
                }
                idx[k] += 1;
                if idx[k] < domains[k].len() {
                    break;
                }
                idx[k] = 0;
                k += 1;
            }
        }
    }

    fn dnf(&self, n: &Nnf) -> Result<Vec<Conj>, ModelError> {
        let limit_err = || ModelError::TooLarge {
            name: self.name.clone(),
            limit: MAX_CLAUSES,
            pos: self.pos,
        };
        Ok(match n {
            Nnf::Lit(l) => vec![Conj {
                lits: vec![l.clone()],
                eqs: Vec::new(),
            }],
            Nnf::Eq(a, b, pos) => match (a, b) {
                (LTerm::Obj(x), LTerm::Obj(y)) => {
                    if (x == y) == *pos {
                        vec![Conj::default()]
                    } else {
                        Vec::new()
                    }
                }
                _ => vec![Conj {
                    lits: Vec::new(),
                    eqs: vec![(*a, *b, *pos)],
                }],
            },
            Nnf::Or(parts) => {
                let mut out = Vec::new();
                for p in parts {
                    out.extend(self.dnf(p)?);
                    if out.len() > MAX_CLAUSES {
                        return Err(limit_err());
                    }
                }
                out
            }
            Nnf::And(parts) => {
                let mut acc = vec![Conj::default()];
                for p in parts {
                    let d = self.dnf(p)?;
                    if d.len() == 1 {
                        for c in &mut acc {
                            c.lits.extend(d[0].lits.iter().cloned());
                            c.eqs.extend(d[0].eqs.iter().copied());
                        }
                        continue;
                    }
                    if acc.len().saturating_mul(d.len()) > MAX_CLAUSES {
                        return Err(limit_err());
                    }
                    let mut next = Vec::with_capacity(acc.len() * d.len());
                    for a in &acc {
                        for b in &d {
                            let mut c = a.clone();
                            c.lits.extend(b.lits.iter().cloned());
                            c.eqs.extend(b.eqs.iter().copied());
                            next.push(c);
                        }
                    }
                    acc = next;
                }
                acc
            }
        }
        .into_iter()
        .filter_map(simplify)
        .collect())
    }

    /// Flattens an effect tree into [`LEffect`]s; `cond` are the enclosing `when` conditions.
    fn effects(
        &mut self,
        e: &Effect,
        cond: &[Nnf],
        locals: &[u32],
        out: &mut Vec<LEffect>,
        cost: &mut Vec<CostTerm>,
    ) -> Result<(), ModelError> {
        match e {
            Effect::And(es) => {
                for e in es {
                    self.effects(e, cond, locals, out, cost)?;
                }
            }
            Effect::Add(a) | Effect::Del(a) => {
                let atom = self.atom(a)?;
                let is_add = matches!(e, Effect::Add(_));
                let clauses = self.dnf(&Nnf::And(cond.to_vec()))?;
                for c in clauses {
                    // Merge into an existing effect with the same condition and locals.
                    let slot = out.iter_mut().find(|x| x.cond == c && x.locals == locals);
                    let target = match slot {
                        Some(t) => t,
                        None => {
                            out.push(LEffect {
                                locals: locals.to_vec(),
                                cond: c,
                                add: Vec::new(),
                                del: Vec::new(),
                            });
                            out.last_mut().expect("just pushed")
                        }
                    };
                    if is_add {
                        target.add.push(atom.clone());
                    } else {
                        target.del.push(atom.clone());
                    }
                }
            }
            Effect::When(c, inner) => {
                let before = self.vars.len();
                let n = self.env.len();
                let nc = self.nnf(c, true)?;
                self.env.truncate(n);
                // Existential variables of the condition quantify the effect universally.
                let mut locals = locals.to_vec();
                locals.extend(before as u32..self.vars.len() as u32);
                let mut cond = cond.to_vec();
                cond.push(nc);
                let mut inner_cost = Vec::new();
                self.effects(inner, &cond, &locals, out, &mut inner_cost)?;
                if !inner_cost.is_empty() {
                    return Err(self.unsupported_cost());
                }
            }
            Effect::Forall(vars, inner) => {
                let n = self.env.len();
                let mut locals = locals.to_vec();
                for v in vars {
                    locals.push(self.new_var(v)?);
                }
                let mut inner_cost = Vec::new();
                self.effects(inner, cond, &locals, out, &mut inner_cost)?;
                self.env.truncate(n);
                if !inner_cost.is_empty() {
                    return Err(self.unsupported_cost());
                }
            }
            Effect::IncreaseCost(expr, _) => match expr {
                NumExpr::Const(v) => cost.push(CostTerm::Const(*v)),
                NumExpr::Func(f) => {
                    let id =
                        self.dm
                            .func(&f.name)
                            .ok_or_else(|| ModelError::UndefinedFunction {
                                name: f.name.clone(),
                                pos: f.pos,
                            })?;
                    let args = f
                        .args
                        .iter()
                        .map(|t| self.term(t, f.pos))
                        .collect::<Result<_, _>>()?;
                    cost.push(CostTerm::Func(id, args));
                }
            },
        }
        Ok(())
    }

    fn unsupported_cost(&self) -> ModelError {
        ModelError::Unsupported {
            what: format!(
                "cost increase inside a conditional or quantified effect of '{}'",
                self.name
            ),
            pos: self.pos,
        }
    }
}

/// Removes duplicate literals; drops the clause if it contains `l` and `not l`.
fn simplify(mut c: Conj) -> Option<Conj> {
    let mut seen: Vec<LLit> = Vec::with_capacity(c.lits.len());
    for l in c.lits.drain(..) {
        if seen
            .iter()
            .any(|s| s.atom == l.atom && s.positive != l.positive)
        {
            return None;
        }
        if !seen.contains(&l) {
            seen.push(l);
        }
    }
    c.lits = seen;
    c.eqs.dedup();
    Some(c)
}

/// Normalises the domain's actions and axioms and the goal for a given set of objects.
/// Universal quantifiers are expanded over the objects; where that makes a formula's DNF
/// exceed [`MAX_CLAUSES`], the formula is compiled again with auxiliary derived predicates
/// instead (see [`normalize_with_axioms`]).
pub fn normalize(
    dm: &DomainModel,
    universe: &Universe,
    goal: &Formula,
) -> Result<NormalTask, ModelError> {
    normalize_impl(dm, universe, goal, false)
}

/// Like [`normalize`], but every universal quantifier in a precondition, effect condition,
/// axiom body or goal becomes an auxiliary derived predicate: `forall v: g` is replaced by
/// `not aux(free)` with the rule `aux(free) <- exists v: not g` (the compilation used by Fast
/// Downward's translator). Linear in the formula size, but the delete-relaxation heuristics
/// ignore the negated auxiliary literal.
pub fn normalize_with_axioms(
    dm: &DomainModel,
    universe: &Universe,
    goal: &Formula,
) -> Result<NormalTask, ModelError> {
    normalize_impl(dm, universe, goal, true)
}

type AuxRef<'r> = Option<&'r std::cell::RefCell<AuxCtx>>;

/// Runs `f` with quantifier expansion (unless `always_aux`), and again with auxiliary axioms
/// when the expansion is too large.
fn attempt<T>(
    always_aux: bool,
    aux: &std::cell::RefCell<AuxCtx>,
    f: impl Fn(AuxRef<'_>) -> Result<T, ModelError>,
) -> Result<T, ModelError> {
    if !always_aux {
        match f(None) {
            Err(ModelError::TooLarge { .. }) => {}
            other => return other,
        }
    }
    f(Some(aux))
}

fn normalize_impl(
    dm: &DomainModel,
    universe: &Universe,
    goal: &Formula,
    always_aux: bool,
) -> Result<NormalTask, ModelError> {
    // Auxiliary predicates are numbered after the domain's predicates and the goal predicate.
    let aux = std::cell::RefCell::new(AuxCtx {
        first: dm.preds.len() as PredId + 1,
        ..AuxCtx::default()
    });
    let mut schemas = Vec::new();
    for (ai, a) in dm.ast.actions.iter().enumerate() {
        let made = attempt(always_aux, &aux, |x| {
            let mut cv = Converter::new(dm, universe, &a.name, a.pos);
            cv.aux = x;
            cv.bind_params(&a.params)?;
            let pre = cv.nnf(&a.precondition, true)?;
            cv.env.truncate(a.params.len());
            let clauses = cv.dnf(&pre)?;
            let mut effects = Vec::new();
            let mut cost = Vec::new();
            cv.effects(&a.effect, &[], &[], &mut effects, &mut cost)?;
            Ok(clauses
                .into_iter()
                .map(|pre| Schema {
                    action: ai,
                    var_types: cv.vars.clone(),
                    n_params: a.params.len(),
                    pre,
                    effects: effects.clone(),
                    cost: cost.clone(),
                })
                .collect::<Vec<_>>())
        })?;
        schemas.extend(made);
    }
    let mut rules = Vec::new();
    for ax in &dm.ast.axioms {
        let pred = dm
            .pred(&ax.head.name)
            .ok_or_else(|| ModelError::UndefinedPredicate {
                name: ax.head.name.clone(),
                pos: ax.head.pos,
            })?;
        let made = attempt(always_aux, &aux, |x| {
            let mut cv = Converter::new(dm, universe, &ax.head.name, ax.pos);
            cv.aux = x;
            let head_vars = cv.bind_params(&ax.head.params)?;
            let body = cv.nnf(&ax.body, true)?;
            Ok(cv
                .dnf(&body)?
                .into_iter()
                .map(|clause| Rule {
                    head: LAtom {
                        pred,
                        args: head_vars.iter().map(|&v| LTerm::Var(v)).collect(),
                    },
                    var_types: cv.vars.clone(),
                    body: clause,
                })
                .collect::<Vec<_>>())
        })?;
        rules.extend(made);
    }
    let (goal_clauses, goal_vars) = attempt(always_aux, &aux, |x| {
        let mut cv = Converter::new(dm, universe, "goal", Pos::default());
        cv.aux = x;
        let g = cv.nnf(goal, true)?;
        Ok((cv.dnf(&g)?, cv.vars))
    })?;
    let ctx = aux.into_inner();
    rules.extend(ctx.rules);
    Ok(NormalTask {
        schemas,
        rules,
        goal: goal_clauses,
        goal_vars,
        n_aux: ctx.count as usize,
    })
}
