//! Grounding: a semi-naive relaxed-reachability fixpoint over the lifted schemas and rules,
//! then instantiation of every action and axiom whose positive preconditions are reachable.
//! Static atoms are evaluated here and never become state variables.

use super::axioms::{stratify, AxiomEvaluator};
use super::join::{join, FactStore, JoinSpec, UNBOUND};
use super::{FactId, GroundAction, GroundCondEffect, GroundRule, Task};
use crate::bitset;
use crate::error::Error;
use crate::fxhash::{FxMap, FxSet};
use crate::model::{DomainModel, FuncId, GroundAtom, ObjId, PredId, PredKind, TypeId, Universe};
use crate::normalize::{Conj, CostTerm, LAtom, LTerm, NormalTask, Rule};

/// Size limits for grounding.
#[derive(Clone, Debug)]
pub struct GroundOptions {
    /// Most ground actions.
    pub max_actions: usize,
    /// Most reachable atoms.
    pub max_atoms: usize,
}

impl Default for GroundOptions {
    fn default() -> Self {
        GroundOptions {
            max_actions: 2_000_000,
            max_atoms: 5_000_000,
        }
    }
}

/// Supplies values of cost functions. `Ok(None)` means "undefined": the action is dropped.
pub trait CostOracle {
    /// The value of `func` on `args`.
    fn cost(&mut self, func: FuncId, args: &[ObjId]) -> Result<Option<f64>, Error>;
}

/// Cost values from a problem's `:init`.
pub struct StaticCosts<'a>(pub &'a FxMap<(FuncId, Box<[ObjId]>), f64>);

impl CostOracle for StaticCosts<'_> {
    fn cost(&mut self, func: FuncId, args: &[ObjId]) -> Result<Option<f64>, Error> {
        Ok(self.0.get(&(func, args.into())).copied())
    }
}

/// A rule of the relaxed (delete- and negation-free) reachability analysis.
struct Relaxed<'a> {
    body: Vec<LAtom>,
    checks: Checks<'a>,
    heads: Vec<LAtom>,
    bind: Vec<u32>,
    var_types: &'a [Vec<TypeId>],
}

/// Conditions checked after a binding is complete: static negative literals and equalities.
#[derive(Clone, Default)]
struct Checks<'a> {
    neg_static: Vec<&'a LAtom>,
    eqs: Vec<(LTerm, LTerm, bool)>,
}

fn resolve(t: LTerm, b: &[ObjId]) -> ObjId {
    match t {
        LTerm::Var(v) => b[v as usize],
        LTerm::Obj(o) => o,
    }
}

fn ground_args(a: &LAtom, b: &[ObjId]) -> Vec<ObjId> {
    a.args.iter().map(|&t| resolve(t, b)).collect()
}

impl Checks<'_> {
    fn holds(&self, store: &FactStore, b: &[ObjId]) -> bool {
        self.eqs
            .iter()
            .all(|&(x, y, eq)| (resolve(x, b) == resolve(y, b)) == eq)
            && !self
                .neg_static
                .iter()
                .any(|a| store.contains(a.pred, &ground_args(a, b)))
    }
}

fn vars_of(atoms: &[&LAtom], eqs: &[(LTerm, LTerm, bool)], extra: &[u32]) -> Vec<u32> {
    let mut vs: Vec<u32> = extra.to_vec();
    let mut push = |t: &LTerm| {
        if let LTerm::Var(v) = t {
            if !vs.contains(v) {
                vs.push(*v);
            }
        }
    };
    for a in atoms {
        a.args.iter().for_each(&mut push);
    }
    for (x, y, _) in eqs {
        push(x);
        push(y);
    }
    vs
}

struct Grounder<'a> {
    dm: &'a DomainModel,
    universe: &'a Universe,
    goal_pred: PredId,
    store: FactStore,
}

impl<'a> Grounder<'a> {
    fn kind(&self, p: PredId) -> PredKind {
        if p >= self.goal_pred {
            // The goal predicate and the auxiliary predicates of the normaliser.
            PredKind::Derived
        } else {
            self.dm.preds[p as usize].kind
        }
    }

    fn is_static(&self, p: PredId) -> bool {
        self.kind(p) == PredKind::Static
    }

    /// Splits a clause into positive atoms to join and the post-binding checks. Negative
    /// literals on fluent/derived predicates are ignored (relaxation).
    fn split<'c>(&self, c: &'c Conj) -> (Vec<LAtom>, Checks<'c>) {
        let pos = c
            .lits
            .iter()
            .filter(|l| l.positive)
            .map(|l| l.atom.clone())
            .collect();
        let neg_static = c
            .lits
            .iter()
            .filter(|l| !l.positive && self.is_static(l.atom.pred))
            .map(|l| &l.atom)
            .collect();
        (
            pos,
            Checks {
                neg_static,
                eqs: c.eqs.clone(),
            },
        )
    }

    /// Whether every type in `var_types[vs]` has at least one object.
    fn inhabited(&self, var_types: &[Vec<TypeId>], vs: &[u32]) -> bool {
        vs.iter().all(|&v| {
            var_types[v as usize]
                .iter()
                .any(|&t| !self.universe.of_type(t).is_empty())
        })
    }

    fn relaxed_rules<'r>(
        &self,
        normal: &'r NormalTask,
        goal_rules: &'r [Rule],
    ) -> Vec<Relaxed<'r>> {
        let mut out = Vec::new();
        for s in &normal.schemas {
            let (pre_pos, pre_checks) = self.split(&s.pre);
            let params: Vec<u32> = (0..s.n_params as u32).collect();
            for e in &s.effects {
                if e.add.is_empty() {
                    continue;
                }
                let (cond_pos, cond_checks) = self.split(&e.cond);
                let mut body = pre_pos.clone();
                body.extend(cond_pos);
                let mut checks = pre_checks.clone();
                checks.neg_static.extend(cond_checks.neg_static);
                checks.eqs.extend(cond_checks.eqs);
                let mut atoms: Vec<&LAtom> = body.iter().collect();
                atoms.extend(e.add.iter());
                atoms.extend(checks.neg_static.iter().copied());
                let bind = vars_of(&atoms, &checks.eqs, &[]);
                // Parameters that nothing mentions only need an object of their type.
                let unused: Vec<u32> = params
                    .iter()
                    .copied()
                    .filter(|p| !bind.contains(p))
                    .collect();
                if !self.inhabited(&s.var_types, &unused) {
                    continue;
                }
                out.push(Relaxed {
                    body,
                    checks,
                    heads: e.add.clone(),
                    bind,
                    var_types: &s.var_types,
                });
            }
        }
        for r in normal.rules.iter().chain(goal_rules) {
            let (body, checks) = self.split(&r.body);
            let mut atoms: Vec<&LAtom> = body.iter().collect();
            atoms.push(&r.head);
            atoms.extend(checks.neg_static.iter().copied());
            let bind = vars_of(&atoms, &checks.eqs, &[]);
            out.push(Relaxed {
                body,
                checks,
                heads: vec![r.head.clone()],
                bind,
                var_types: &r.var_types,
            });
        }
        out
    }

    /// Semi-naive fixpoint of the relaxed rules.
    fn reach(&mut self, rules: &[Relaxed<'_>], max_atoms: usize) -> Result<(), Error> {
        let n = self.store.n_preds();
        let mut old = vec![0u32; n];
        let mut first = true;
        let mut total: usize = (0..n as PredId).map(|p| self.store.count(p)).sum();
        loop {
            let cur: Vec<u32> = (0..n as PredId)
                .map(|p| self.store.count(p) as u32)
                .collect();
            let mut found: Vec<(PredId, Vec<ObjId>)> = Vec::new();
            for r in rules {
                let mut binding = vec![UNBOUND; r.var_types.len()];
                let mut emit = |b: &[ObjId]| {
                    if r.checks.holds(&self.store, b) {
                        for h in &r.heads {
                            let args = ground_args(h, b);
                            if !self.store.contains(h.pred, &args) {
                                found.push((h.pred, args));
                            }
                        }
                    }
                    true
                };
                if r.body.is_empty() {
                    if first {
                        let spec = JoinSpec {
                            atoms: &[],
                            ranges: &[],
                            bind: &r.bind,
                            var_types: r.var_types,
                        };
                        join(&self.store, self.universe, &spec, &mut binding, &mut emit);
                    }
                    continue;
                }
                for i in 0..r.body.len() {
                    let pi = r.body[i].pred as usize;
                    if old[pi] == cur[pi] {
                        continue;
                    }
                    let ranges: Vec<(u32, u32)> = r
                        .body
                        .iter()
                        .enumerate()
                        .map(|(j, a)| {
                            let p = a.pred as usize;
                            match j.cmp(&i) {
                                std::cmp::Ordering::Less => (0, old[p]),
                                std::cmp::Ordering::Equal => (old[p], cur[p]),
                                std::cmp::Ordering::Greater => (0, cur[p]),
                            }
                        })
                        .collect();
                    let spec = JoinSpec {
                        atoms: &r.body,
                        ranges: &ranges,
                        bind: &r.bind,
                        var_types: r.var_types,
                    };
                    join(&self.store, self.universe, &spec, &mut binding, &mut emit);
                }
            }
            let mut any = false;
            for (p, args) in found {
                if self.store.insert(p, &args) {
                    any = true;
                    total += 1;
                }
            }
            if total > max_atoms {
                return Err(Error::Limit {
                    what: "number of reachable atoms",
                    limit: max_atoms,
                });
            }
            if !any {
                return Ok(());
            }
            old = cur;
            first = false;
        }
    }

    /// All complete bindings of a clause over the final store, with `pre` pre-bound.
    fn bindings(
        &self,
        c: &Conj,
        var_types: &[Vec<TypeId>],
        must_bind: &[u32],
        pre: &[ObjId],
    ) -> Vec<Vec<ObjId>> {
        let (pos, checks) = self.split(c);
        let atoms: Vec<&LAtom> = c.lits.iter().map(|l| &l.atom).collect();
        let bind = vars_of(&atoms, &checks.eqs, must_bind);
        let ranges: Vec<(u32, u32)> = pos
            .iter()
            .map(|a| (0, self.store.count(a.pred) as u32))
            .collect();
        let spec = JoinSpec {
            atoms: &pos,
            ranges: &ranges,
            bind: &bind,
            var_types,
        };
        let mut binding = pre.to_vec();
        binding.resize(var_types.len(), UNBOUND);
        let mut out = Vec::new();
        join(&self.store, self.universe, &spec, &mut binding, &mut |b| {
            if checks.holds(&self.store, b) {
                out.push(b.to_vec());
            }
            true
        });
        out
    }
}

/// Interns state variables and static support atoms while building ground operators.
struct Builder {
    facts: Vec<GroundAtom>,
    fact_index: FxMap<GroundAtom, FactId>,
    statics: Vec<GroundAtom>,
    static_index: FxMap<GroundAtom, u32>,
}

impl Builder {
    fn fact(&self, pred: PredId, args: Vec<ObjId>) -> Option<FactId> {
        self.fact_index.get(&GroundAtom::new(pred, args)).copied()
    }

    fn support(&mut self, pred: PredId, args: Vec<ObjId>) -> u32 {
        let a = GroundAtom::new(pred, args);
        if let Some(&i) = self.static_index.get(&a) {
            return i;
        }
        let i = self.statics.len() as u32;
        self.statics.push(a.clone());
        self.static_index.insert(a, i);
        i
    }
}

/// Ground literals of a clause: (positive facts, negative facts, static support), or `None`
/// when a positive literal is unreachable.
fn ground_clause(
    g: &Grounder<'_>,
    bld: &mut Builder,
    c: &Conj,
    b: &[ObjId],
) -> Option<(Vec<FactId>, Vec<FactId>, Vec<u32>)> {
    let (mut pos, mut neg, mut sup) = (Vec::new(), Vec::new(), Vec::new());
    for l in &c.lits {
        let args = ground_args(&l.atom, b);
        if g.is_static(l.atom.pred) {
            if l.positive {
                sup.push(bld.support(l.atom.pred, args));
            }
            continue;
        }
        match (bld.fact(l.atom.pred, args), l.positive) {
            (Some(f), true) => pos.push(f),
            (None, true) => return None,
            (Some(f), false) => neg.push(f),
            (None, false) => {}
        }
    }
    for v in [&mut pos, &mut neg] {
        v.sort_unstable();
        v.dedup();
    }
    sup.sort_unstable();
    sup.dedup();
    if pos.iter().any(|f| neg.binary_search(f).is_ok()) {
        return None;
    }
    Some((pos, neg, sup))
}

/// Grounds a normalised task over `universe`, starting from the atoms `init`.
pub fn ground(
    dm: &DomainModel,
    universe: &Universe,
    init: &[GroundAtom],
    normal: &NormalTask,
    use_costs: bool,
    costs: &mut dyn CostOracle,
    opts: &GroundOptions,
) -> Result<Task, Error> {
    let goal_pred = dm.preds.len() as PredId;
    let n_preds = dm.preds.len() + 1 + normal.n_aux;
    let mut g = Grounder {
        dm,
        universe,
        goal_pred,
        store: FactStore::new(n_preds),
    };
    for a in init {
        g.store.insert(a.pred, &a.args);
    }
    // A goal that is one ground conjunction is used directly; otherwise rules derive @goal.
    let simple_goal = normal.goal.len() == 1
        && normal.goal[0].eqs.is_empty()
        && normal.goal[0]
            .lits
            .iter()
            .all(|l| l.atom.args.iter().all(|t| matches!(t, LTerm::Obj(_))));
    let goal_rules: Vec<Rule> = if simple_goal {
        Vec::new()
    } else {
        normal
            .goal
            .iter()
            .map(|c| Rule {
                head: LAtom {
                    pred: goal_pred,
                    args: Vec::new(),
                },
                var_types: normal.goal_vars.clone(),
                body: c.clone(),
            })
            .collect()
    };
    let relaxed = g.relaxed_rules(normal, &goal_rules);
    g.reach(&relaxed, opts.max_atoms)?;
    drop(relaxed);

    let mut bld = Builder {
        facts: Vec::new(),
        fact_index: FxMap::default(),
        statics: Vec::new(),
        static_index: FxMap::default(),
    };
    for p in 0..n_preds as PredId {
        if g.is_static(p) {
            continue;
        }
        for args in g.store.of(p) {
            let a = GroundAtom::new(p, args.clone());
            bld.fact_index.insert(a.clone(), bld.facts.len() as FactId);
            bld.facts.push(a);
        }
    }

    // Actions.
    let mut actions = Vec::new();
    // (schema, arguments, positive preconditions, negative preconditions) already emitted.
    type ActionKey = (u32, Box<[ObjId]>, Vec<FactId>, Vec<FactId>);
    let mut seen: FxSet<ActionKey> = FxSet::default();
    for s in &normal.schemas {
        let params: Vec<u32> = (0..s.n_params as u32).collect();
        for b in g.bindings(&s.pre, &s.var_types, &params, &[]) {
            let Some((pre_pos, pre_neg, support)) = ground_clause(&g, &mut bld, &s.pre, &b) else {
                continue;
            };
            let args: Box<[ObjId]> = b[..s.n_params].into();
            if !seen.insert((
                s.action as u32,
                args.clone(),
                pre_pos.clone(),
                pre_neg.clone(),
            )) {
                continue;
            }
            let mut cost = 0.0;
            let mut defined = true;
            if use_costs {
                for t in &s.cost {
                    match t {
                        CostTerm::Const(c) => cost += c,
                        CostTerm::Func(f, fargs) => {
                            let a: Vec<ObjId> = fargs.iter().map(|&t| resolve(t, &b)).collect();
                            match costs.cost(*f, &a)? {
                                Some(c) => cost += c,
                                None => defined = false,
                            }
                        }
                    }
                }
            } else {
                cost = 1.0;
            }
            if !defined {
                tracing::debug!(action = %dm.ast.actions[s.action].name, "cost function undefined; action dropped");
                continue;
            }
            let mut act = GroundAction {
                action: s.action as u32,
                args,
                pre_pos,
                pre_neg,
                add: Vec::new(),
                del: Vec::new(),
                cond: Vec::new(),
                cost,
                support,
            };
            for e in &s.effects {
                let local_bindings =
                    if e.locals.is_empty() && e.cond.lits.is_empty() && e.cond.eqs.is_empty() {
                        vec![b.clone()]
                    } else {
                        g.bindings(&e.cond, &s.var_types, &e.locals, &b)
                    };
                for lb in local_bindings {
                    let Some((pos, neg, sup)) = ground_clause(&g, &mut bld, &e.cond, &lb) else {
                        continue;
                    };
                    let add: Vec<FactId> = e
                        .add
                        .iter()
                        .filter_map(|a| bld.fact(a.pred, ground_args(a, &lb)))
                        .collect();
                    let del: Vec<FactId> = e
                        .del
                        .iter()
                        .filter_map(|a| bld.fact(a.pred, ground_args(a, &lb)))
                        .collect();
                    if pos.is_empty() && neg.is_empty() {
                        act.add.extend(add);
                        act.del.extend(del);
                        act.support.extend(sup);
                    } else if !add.is_empty() || !del.is_empty() {
                        act.cond.push(GroundCondEffect {
                            pos,
                            neg,
                            add,
                            del,
                            support: sup,
                        });
                    }
                }
            }
            act.add.sort_unstable();
            act.add.dedup();
            act.del.sort_unstable();
            act.del.dedup();
            act.del.retain(|f| act.add.binary_search(f).is_err());
            act.support.sort_unstable();
            act.support.dedup();
            actions.push(act);
            if actions.len() > opts.max_actions {
                return Err(Error::Limit {
                    what: "number of ground actions",
                    limit: opts.max_actions,
                });
            }
        }
    }

    // Axioms.
    let all_rules: Vec<&Rule> = normal.rules.iter().chain(&goal_rules).collect();
    let owned: Vec<Rule> = all_rules.iter().map(|r| (*r).clone()).collect();
    let strata = stratify(dm, &owned, n_preds)?;
    let mut ground_rules = Vec::new();
    for r in &all_rules {
        let head_vars: Vec<u32> = r
            .head
            .args
            .iter()
            .filter_map(|t| match t {
                LTerm::Var(v) => Some(*v),
                LTerm::Obj(_) => None,
            })
            .collect();
        for b in g.bindings(&r.body, &r.var_types, &head_vars, &[]) {
            let Some((pos, neg, support)) = ground_clause(&g, &mut bld, &r.body, &b) else {
                continue;
            };
            let Some(head) = bld.fact(r.head.pred, ground_args(&r.head, &b)) else {
                continue;
            };
            ground_rules.push((
                strata[r.head.pred as usize],
                GroundRule {
                    head,
                    pos,
                    neg,
                    support,
                },
            ));
        }
    }
    let derived: Vec<FactId> = (0..bld.facts.len() as FactId)
        .filter(|&f| g.kind(bld.facts[f as usize].pred) == PredKind::Derived)
        .collect();
    let n_facts = bld.facts.len();
    let axioms = AxiomEvaluator::new(ground_rules, derived, n_facts);

    // Goal.
    let mut goal_reachable = true;
    let (mut goal_pos, mut goal_neg) = (Vec::new(), Vec::new());
    if simple_goal {
        for l in &normal.goal[0].lits {
            let args = ground_args(&l.atom, &[]);
            if g.is_static(l.atom.pred) {
                if g.store.contains(l.atom.pred, &args) != l.positive {
                    goal_reachable = false;
                }
                continue;
            }
            match (bld.fact(l.atom.pred, args), l.positive) {
                (Some(f), true) => goal_pos.push(f),
                (None, true) => goal_reachable = false,
                (Some(f), false) => goal_neg.push(f),
                (None, false) => {}
            }
        }
    } else {
        match bld.fact(goal_pred, Vec::new()) {
            Some(f) => goal_pos.push(f),
            None => goal_reachable = false,
        }
    }

    // Initial state.
    let mut state = vec![0u64; bitset::words(n_facts)];
    for a in init {
        if let Some(&f) = bld.fact_index.get(a) {
            bitset::set(&mut state, f);
        }
    }
    let mut counters = Vec::new();
    axioms.evaluate(&mut state, &mut counters, None);
    let is_derived = bld
        .facts
        .iter()
        .map(|a| g.kind(a.pred) == PredKind::Derived)
        .collect();
    Ok(Task {
        facts: bld.facts,
        fact_index: bld.fact_index,
        is_derived,
        actions,
        axioms,
        init: state,
        goal_pos,
        goal_neg,
        goal_reachable,
        static_atoms: bld.statics,
        use_costs,
    })
}
