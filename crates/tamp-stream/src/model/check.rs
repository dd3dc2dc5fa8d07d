//! Typing and validation of domains and problems: every predicate, function, type, object and
//! variable must be declared and used with the right arity and compatible types.

use super::types::{ObjId, TypeId, TypeTable, Universe};
use super::{FuncId, GroundAtom, PredId};
use crate::error::ModelError;
use crate::fxhash::FxMap;
use crate::pddl::ast::*;
use crate::pddl::{Pos, SUPPORTED_REQUIREMENTS};

/// How a predicate's truth can change.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PredKind {
    /// Never changed by an action: fixed by `:init` (and by streams).
    Static,
    /// Added or deleted by some action effect.
    Fluent,
    /// Defined by `(:derived ...)` rules.
    Derived,
}

/// A declared predicate.
#[derive(Clone, Debug)]
pub struct PredInfo {
    /// Name.
    pub name: String,
    /// Type alternatives of each parameter.
    pub params: Vec<Vec<TypeId>>,
    /// Static, fluent or derived.
    pub kind: PredKind,
    /// Whether it occurs in a condition (precondition, effect condition, axiom body).
    pub read: bool,
    /// Whether it occurs under negation in a condition or the goal.
    pub negated: bool,
    /// Where it is declared.
    pub pos: Pos,
}

/// Where a function's values come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FuncKind {
    /// `total-cost`, the metric.
    TotalCost,
    /// Values listed in the problem's `:init`.
    Static,
    /// Computed by a Rust cost function declared in `stream.pddl`.
    Stream,
}

/// A declared function.
#[derive(Clone, Debug)]
pub struct FuncInfo {
    /// Name.
    pub name: String,
    /// Type alternatives of each parameter.
    pub params: Vec<Vec<TypeId>>,
    /// Source of values.
    pub kind: FuncKind,
    /// Where it is declared.
    pub pos: Pos,
}

/// A checked domain.
#[derive(Clone, Debug)]
pub struct DomainModel {
    /// The syntax tree.
    pub ast: Domain,
    /// Type hierarchy.
    pub types: TypeTable,
    /// Predicates, indexed by [`PredId`].
    pub preds: Vec<PredInfo>,
    pred_index: FxMap<String, PredId>,
    /// Functions, indexed by [`FuncId`].
    pub funcs: Vec<FuncInfo>,
    func_index: FxMap<String, FuncId>,
    /// Domain constants with their types.
    pub constants: Vec<(String, Vec<TypeId>)>,
}

impl DomainModel {
    /// Looks a predicate up by name.
    pub fn pred(&self, name: &str) -> Option<PredId> {
        self.pred_index.get(name).copied()
    }

    /// Looks a function up by name.
    pub fn func(&self, name: &str) -> Option<FuncId> {
        self.func_index.get(name).copied()
    }

    /// Looks an action up by name.
    pub fn action(&self, name: &str) -> Option<&Action> {
        self.ast.actions.iter().find(|a| a.name == name)
    }
}

/// A checked problem.
#[derive(Clone, Debug)]
pub struct ProblemModel {
    /// The syntax tree.
    pub ast: Problem,
    /// Constants and objects, in that order, with their types.
    pub universe: Universe,
    /// Initial true atoms (deduplicated, in file order).
    pub init: Vec<GroundAtom>,
    /// Values of static functions from `(= (f ..) v)`.
    pub func_values: FxMap<(FuncId, Box<[ObjId]>), f64>,
    /// Whether costs count (`:metric minimize (total-cost)`); otherwise every action costs 1.
    pub use_costs: bool,
}

type Scope = Vec<(String, Vec<TypeId>)>;

/// Checks a domain. `stream_functions` are cost functions declared in a stream file, which
/// actions may use without declaring them in `:functions`.
pub fn check_domain(
    ast: Domain,
    stream_functions: &[Signature],
) -> Result<DomainModel, ModelError> {
    for (r, pos) in &ast.requirements {
        let ok = SUPPORTED_REQUIREMENTS.contains(&r.as_str())
            || matches!(r.as_str(), ":fluents" | ":numeric-fluents");
        if !ok {
            return Err(ModelError::Unsupported {
                what: format!("requirement '{r}'"),
                pos: *pos,
            });
        }
    }
    let types = TypeTable::build(&ast.types)?;
    let mut dm = DomainModel {
        types,
        preds: Vec::new(),
        pred_index: FxMap::default(),
        funcs: Vec::new(),
        func_index: FxMap::default(),
        constants: Vec::new(),
        ast: Domain::default(),
    };
    for sig in &ast.predicates {
        if sig.name == "=" {
            return Err(ModelError::Duplicate {
                what: "predicate",
                name: sig.name.clone(),
                pos: sig.pos,
            });
        }
        let params = resolve_params(&dm.types, &sig.params)?;
        let id = dm.preds.len() as PredId;
        if dm.pred_index.insert(sig.name.clone(), id).is_some() {
            return Err(ModelError::Duplicate {
                what: "predicate",
                name: sig.name.clone(),
                pos: sig.pos,
            });
        }
        dm.preds.push(PredInfo {
            name: sig.name.clone(),
            params,
            kind: PredKind::Static,
            read: false,
            negated: false,
            pos: sig.pos,
        });
    }
    for sig in &ast.functions {
        add_function(&mut dm, sig, false)?;
    }
    for sig in stream_functions {
        add_function(&mut dm, sig, true)?;
    }
    let mut constants = FxMap::default();
    for c in &ast.constants {
        let ts = dm.types.resolve(&c.types, c.pos)?;
        if constants.insert(c.name.clone(), ts.clone()).is_some() {
            return Err(ModelError::Duplicate {
                what: "constant",
                name: c.name.clone(),
                pos: c.pos,
            });
        }
        dm.constants.push((c.name.clone(), ts));
    }
    // Predicate kinds: derived heads first, then effects.
    for ax in &ast.axioms {
        let id = dm
            .pred(&ax.head.name)
            .ok_or_else(|| ModelError::UndefinedPredicate {
                name: ax.head.name.clone(),
                pos: ax.head.pos,
            })?;
        dm.preds[id as usize].kind = PredKind::Derived;
    }
    let mut names = FxMap::default();
    for a in &ast.actions {
        if names.insert(a.name.clone(), ()).is_some() {
            return Err(ModelError::Duplicate {
                what: "action",
                name: a.name.clone(),
                pos: a.pos,
            });
        }
        mark_fluents(&mut dm, &a.effect)?;
    }
    let checker = Checker {
        dm: &dm,
        objects: &constants,
    };
    let mut reads = Vec::new();
    for a in &ast.actions {
        let mut scope = params_scope(&dm.types, &a.params)?;
        check_unique_vars(&a.params)?;
        checker.formula(&a.precondition, &mut scope, true, &mut reads)?;
        checker.effect(&a.effect, &mut scope, &mut reads)?;
    }
    for ax in &ast.axioms {
        let id = dm.pred(&ax.head.name).expect("checked above");
        let declared = &dm.preds[id as usize];
        let head_types = resolve_params(&dm.types, &ax.head.params)?;
        if head_types.len() != declared.params.len() {
            return Err(ModelError::ArityMismatch {
                name: ax.head.name.clone(),
                expected: declared.params.len(),
                got: head_types.len(),
                pos: ax.head.pos,
            });
        }
        check_unique_vars(&ax.head.params)?;
        let mut scope = params_scope(&dm.types, &ax.head.params)?;
        checker.formula(&ax.body, &mut scope, true, &mut reads)?;
    }
    for (pred, positive) in reads {
        let info = &mut dm.preds[pred as usize];
        info.read = true;
        info.negated |= !positive;
    }
    dm.ast = ast;
    Ok(dm)
}

fn add_function(
    dm: &mut DomainModel,
    sig: &Signature,
    from_streams: bool,
) -> Result<(), ModelError> {
    let params = resolve_params(&dm.types, &sig.params)?;
    if let Some(&id) = dm.func_index.get(&sig.name) {
        let f = &mut dm.funcs[id as usize];
        if !from_streams {
            return Err(ModelError::Duplicate {
                what: "function",
                name: sig.name.clone(),
                pos: sig.pos,
            });
        }
        if f.params.len() != params.len() {
            return Err(ModelError::ArityMismatch {
                name: sig.name.clone(),
                expected: f.params.len(),
                got: params.len(),
                pos: sig.pos,
            });
        }
        f.kind = FuncKind::Stream;
        return Ok(());
    }
    let kind = if from_streams {
        FuncKind::Stream
    } else if sig.name == "total-cost" {
        FuncKind::TotalCost
    } else {
        FuncKind::Static
    };
    dm.func_index
        .insert(sig.name.clone(), dm.funcs.len() as FuncId);
    dm.funcs.push(FuncInfo {
        name: sig.name.clone(),
        params,
        kind,
        pos: sig.pos,
    });
    Ok(())
}

fn resolve_params(types: &TypeTable, params: &[TypedName]) -> Result<Vec<Vec<TypeId>>, ModelError> {
    params
        .iter()
        .map(|p| types.resolve(&p.types, p.pos))
        .collect()
}

fn params_scope(types: &TypeTable, params: &[TypedName]) -> Result<Scope, ModelError> {
    params
        .iter()
        .map(|p| Ok((p.name.clone(), types.resolve(&p.types, p.pos)?)))
        .collect()
}

fn check_unique_vars(params: &[TypedName]) -> Result<(), ModelError> {
    for (i, p) in params.iter().enumerate() {
        if params[..i].iter().any(|q| q.name == p.name) {
            return Err(ModelError::Duplicate {
                what: "parameter",
                name: p.name.clone(),
                pos: p.pos,
            });
        }
    }
    Ok(())
}

fn mark_fluents(dm: &mut DomainModel, e: &Effect) -> Result<(), ModelError> {
    match e {
        Effect::Add(a) | Effect::Del(a) => {
            let id = dm
                .pred(&a.pred)
                .ok_or_else(|| ModelError::UndefinedPredicate {
                    name: a.pred.clone(),
                    pos: a.pos,
                })?;
            let p = &mut dm.preds[id as usize];
            if p.kind == PredKind::Derived {
                return Err(ModelError::DerivedMisused {
                    name: a.pred.clone(),
                    place: "set by an effect",
                    pos: a.pos,
                });
            }
            p.kind = PredKind::Fluent;
        }
        Effect::And(es) => {
            for e in es {
                mark_fluents(dm, e)?;
            }
        }
        Effect::When(_, e) | Effect::Forall(_, e) => mark_fluents(dm, e)?,
        Effect::IncreaseCost(..) => {}
    }
    Ok(())
}

/// Scope and type checks for formulas and effects.
pub(crate) struct Checker<'a> {
    pub dm: &'a DomainModel,
    pub objects: &'a FxMap<String, Vec<TypeId>>,
}

impl Checker<'_> {
    fn term_types(&self, t: &Term, scope: &Scope, pos: Pos) -> Result<Vec<TypeId>, ModelError> {
        match t {
            Term::Var(v) => scope
                .iter()
                .rev()
                .find(|(n, _)| n == v)
                .map(|(_, ts)| ts.clone())
                .ok_or_else(|| ModelError::UnboundVariable {
                    name: v.clone(),
                    pos,
                }),
            Term::Const(c) => {
                self.objects
                    .get(c)
                    .cloned()
                    .ok_or_else(|| ModelError::UndefinedObject {
                        name: c.clone(),
                        pos,
                    })
            }
        }
    }

    fn args(
        &self,
        name: &str,
        params: &[Vec<TypeId>],
        args: &[Term],
        scope: &Scope,
        pos: Pos,
    ) -> Result<(), ModelError> {
        if params.len() != args.len() {
            return Err(ModelError::ArityMismatch {
                name: name.to_string(),
                expected: params.len(),
                got: args.len(),
                pos,
            });
        }
        let types = &self.dm.types;
        for (param, arg) in params.iter().zip(args) {
            let got = self.term_types(arg, scope, pos)?;
            let ok = match arg {
                Term::Const(_) => got
                    .iter()
                    .any(|&g| param.iter().any(|&p| types.is_subtype(g, p))),
                Term::Var(_) => types.compatible(&got, param),
            };
            if !ok {
                return Err(ModelError::TypeMismatch {
                    name: name.to_string(),
                    arg: arg.name().to_string(),
                    expected: types.describe(param),
                    got: types.describe(&got),
                    pos,
                });
            }
        }
        Ok(())
    }

    /// Checks an atom and returns its predicate.
    pub fn atom(&self, a: &Atom, scope: &Scope) -> Result<PredId, ModelError> {
        let id = self
            .dm
            .pred(&a.pred)
            .ok_or_else(|| ModelError::UndefinedPredicate {
                name: a.pred.clone(),
                pos: a.pos,
            })?;
        self.args(
            &a.pred,
            &self.dm.preds[id as usize].params,
            &a.args,
            scope,
            a.pos,
        )?;
        Ok(id)
    }

    /// Checks a formula; `reads` collects (predicate, occurs positively).
    pub fn formula(
        &self,
        f: &Formula,
        scope: &mut Scope,
        positive: bool,
        reads: &mut Vec<(PredId, bool)>,
    ) -> Result<(), ModelError> {
        match f {
            Formula::True => Ok(()),
            Formula::Atom(a) => {
                let id = self.atom(a, scope)?;
                reads.push((id, positive));
                Ok(())
            }
            Formula::Eq(a, b, pos) => {
                self.term_types(a, scope, *pos)?;
                self.term_types(b, scope, *pos)?;
                Ok(())
            }
            Formula::Not(g) => self.formula(g, scope, !positive, reads),
            Formula::And(gs) | Formula::Or(gs) => {
                for g in gs {
                    self.formula(g, scope, positive, reads)?;
                }
                Ok(())
            }
            Formula::Imply(a, b) => {
                self.formula(a, scope, !positive, reads)?;
                self.formula(b, scope, positive, reads)
            }
            Formula::Exists(vars, g) | Formula::Forall(vars, g) => {
                let n = scope.len();
                scope.extend(params_scope(&self.dm.types, vars)?);
                let r = self.formula(g, scope, positive, reads);
                scope.truncate(n);
                r
            }
        }
    }

    fn effect(
        &self,
        e: &Effect,
        scope: &mut Scope,
        reads: &mut Vec<(PredId, bool)>,
    ) -> Result<(), ModelError> {
        match e {
            Effect::Add(a) | Effect::Del(a) => self.atom(a, scope).map(|_| ()),
            Effect::And(es) => es.iter().try_for_each(|e| self.effect(e, scope, reads)),
            Effect::When(c, e) => {
                self.formula(c, scope, true, reads)?;
                self.effect(e, scope, reads)
            }
            Effect::Forall(vars, e) => {
                let n = scope.len();
                scope.extend(params_scope(&self.dm.types, vars)?);
                let r = self.effect(e, scope, reads);
                scope.truncate(n);
                r
            }
            Effect::IncreaseCost(NumExpr::Const(v), pos) => {
                if *v < 0.0 {
                    Err(ModelError::BadNumber {
                        value: v.to_string(),
                        why: "action costs must be >= 0",
                        pos: *pos,
                    })
                } else {
                    Ok(())
                }
            }
            Effect::IncreaseCost(NumExpr::Func(f), _) => {
                let id = self
                    .dm
                    .func(&f.name)
                    .ok_or_else(|| ModelError::UndefinedFunction {
                        name: f.name.clone(),
                        pos: f.pos,
                    })?;
                self.args(
                    &f.name,
                    &self.dm.funcs[id as usize].params,
                    &f.args,
                    scope,
                    f.pos,
                )
            }
        }
    }
}

/// Checks a problem against its domain and builds the object universe and initial facts.
pub fn check_problem(dm: &mut DomainModel, ast: Problem) -> Result<ProblemModel, ModelError> {
    if ast.domain.0 != dm.ast.name {
        return Err(ModelError::DomainMismatch {
            expected: dm.ast.name.clone(),
            got: ast.domain.0.clone(),
            pos: ast.domain.1,
        });
    }
    let mut universe = Universe::new(&dm.types);
    let mut objects: FxMap<String, Vec<TypeId>> = FxMap::default();
    for (name, ts) in &dm.constants {
        universe.add(name, ts);
        objects.insert(name.clone(), ts.clone());
    }
    for o in &ast.objects {
        let ts = dm.types.resolve(&o.types, o.pos)?;
        if objects.insert(o.name.clone(), ts.clone()).is_some() {
            return Err(ModelError::Duplicate {
                what: "object",
                name: o.name.clone(),
                pos: o.pos,
            });
        }
        universe.add(&o.name, &ts);
    }
    let checker = Checker {
        dm,
        objects: &objects,
    };
    let mut init = Vec::new();
    let mut seen = crate::fxhash::FxSet::default();
    let mut func_values = FxMap::default();
    for item in &ast.init {
        match item {
            InitItem::Atom(a) => {
                let id = checker.atom(a, &Vec::new())?;
                if dm.preds[id as usize].kind == PredKind::Derived {
                    return Err(ModelError::DerivedMisused {
                        name: a.pred.clone(),
                        place: "listed in :init",
                        pos: a.pos,
                    });
                }
                let args: Box<[ObjId]> = a
                    .args
                    .iter()
                    .map(|t| universe.get(t.name()).expect("checked"))
                    .collect();
                let g = GroundAtom::new(id, args);
                if seen.insert(g.clone()) {
                    init.push(g);
                }
            }
            InitItem::FuncValue(f, v) => {
                let id = dm
                    .func(&f.name)
                    .ok_or_else(|| ModelError::UndefinedFunction {
                        name: f.name.clone(),
                        pos: f.pos,
                    })?;
                checker.args(
                    &f.name,
                    &dm.funcs[id as usize].params,
                    &f.args,
                    &Vec::new(),
                    f.pos,
                )?;
                if dm.funcs[id as usize].kind == FuncKind::TotalCost {
                    continue;
                }
                if *v < 0.0 {
                    return Err(ModelError::BadNumber {
                        value: v.to_string(),
                        why: "function values used as costs must be >= 0",
                        pos: f.pos,
                    });
                }
                let args: Box<[ObjId]> = f
                    .args
                    .iter()
                    .map(|t| universe.get(t.name()).expect("checked"))
                    .collect();
                func_values.insert((id, args), *v);
            }
        }
    }
    let mut reads = Vec::new();
    checker.formula(&ast.goal, &mut Vec::new(), true, &mut reads)?;
    for (pred, positive) in reads {
        dm.preds[pred as usize].negated |= !positive;
    }
    Ok(ProblemModel {
        use_costs: ast.metric.is_some(),
        ast,
        universe,
        init,
        func_values,
    })
}
