//! An independent plan validator. It works on the syntax tree and plain strings only (no
//! grounding, no normalisation, no bit sets): it simulates the plan step by step, evaluating
//! preconditions, conditional and quantified effects, derived predicates (stratified
//! negation as failure), costs and the goal directly by their PDDL semantics.

use crate::pddl::ast::{Domain, Effect, Formula, NumExpr, Term};
use std::collections::{BTreeMap, BTreeSet, HashMap};

/// A ground atom as strings.
pub type StrAtom = (String, Vec<String>);

/// One step of a plan: an action name and its arguments.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct PlanStep {
    /// Action name.
    pub action: String,
    /// Object names bound to the action's parameters.
    pub args: Vec<String>,
}

impl std::fmt::Display for PlanStep {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "({}", self.action)?;
        for a in &self.args {
            write!(f, " {a}")?;
        }
        write!(f, ")")
    }
}

/// Why a plan is invalid.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ValidationError {
    /// The step names no action of the domain.
    #[error("step {step}: unknown action '{action}'")]
    UnknownAction {
        /// 0-based step index.
        step: usize,
        /// The name.
        action: String,
    },
    /// Wrong number of arguments.
    #[error("step {step}: '{action}' takes {expected} argument(s), got {got}")]
    WrongArity {
        /// Step index.
        step: usize,
        /// Action.
        action: String,
        /// Parameters declared.
        expected: usize,
        /// Arguments given.
        got: usize,
    },
    /// An argument is not an object, or has the wrong type.
    #[error("step {step}: argument '{arg}' of '{action}' is not an object of type {expected}")]
    BadArgument {
        /// Step index.
        step: usize,
        /// Action.
        action: String,
        /// The argument.
        arg: String,
        /// Required type.
        expected: String,
    },
    /// The precondition does not hold.
    #[error("step {step}: precondition of {what} does not hold")]
    PreconditionFalse {
        /// Step index.
        step: usize,
        /// The step, formatted.
        what: String,
    },
    /// A cost function has no value for the step.
    #[error("step {step}: cost function '{function}' is undefined for {what}")]
    UndefinedCost {
        /// Step index.
        step: usize,
        /// Function.
        function: String,
        /// The step, formatted.
        what: String,
    },
    /// The final state does not satisfy the goal.
    #[error("the goal does not hold after the plan")]
    GoalFalse,
}

/// Everything the validator needs besides the plan.
pub struct ValidationInput<'a> {
    /// The domain.
    pub domain: &'a Domain,
    /// Objects (domain constants included) with their declared type names.
    pub objects: &'a [(String, Vec<String>)],
    /// Atoms true initially (static facts included).
    pub init: &'a [StrAtom],
    /// The goal.
    pub goal: &'a Formula,
    /// Whether action costs count (otherwise each step costs 1).
    pub use_costs: bool,
    /// Values of cost functions: `(name, args) -> value`.
    pub function_value: &'a dyn Fn(&str, &[String]) -> Option<f64>,
}

/// The outcome of a successful validation.
#[derive(Clone, Debug, PartialEq)]
pub struct ValidationReport {
    /// Total cost.
    pub cost: f64,
    /// Number of steps.
    pub steps: usize,
}

type State = BTreeSet<StrAtom>;
type Env = Vec<(String, String)>;

struct Validator<'a> {
    input: &'a ValidationInput<'a>,
    parents: HashMap<&'a str, Vec<&'a str>>,
    objects: Vec<(&'a str, Vec<&'a str>)>,
    derived_strata: Vec<Vec<usize>>,
}

impl<'a> Validator<'a> {
    fn new(input: &'a ValidationInput<'a>) -> Self {
        let mut parents: HashMap<&str, Vec<&str>> = HashMap::new();
        for t in &input.domain.types {
            parents
                .entry(t.name.as_str())
                .or_default()
                .extend(t.parents.iter().map(String::as_str));
        }
        let objects = input
            .objects
            .iter()
            .map(|(n, ts)| (n.as_str(), ts.iter().map(String::as_str).collect()))
            .collect();
        let mut v = Validator {
            input,
            parents,
            objects,
            derived_strata: Vec::new(),
        };
        v.derived_strata = v.strata();
        v
    }

    /// Whether type `t` is `want` or below it.
    fn is_subtype(&self, t: &str, want: &str) -> bool {
        if want == "object" || t == want {
            return true;
        }
        let mut stack = vec![t];
        let mut seen = BTreeSet::new();
        while let Some(u) = stack.pop() {
            if u == want {
                return true;
            }
            if seen.insert(u) {
                if let Some(ps) = self.parents.get(u) {
                    stack.extend(ps.iter().copied());
                }
            }
        }
        false
    }

    fn has_type(&self, obj: &str, want: &[String]) -> bool {
        self.objects
            .iter()
            .find(|(n, _)| *n == obj)
            .is_some_and(|(_, ts)| {
                ts.iter()
                    .any(|t| want.iter().any(|w| self.is_subtype(t, w)))
            })
    }

    fn objects_of(&self, want: &[String]) -> Vec<&'a str> {
        self.objects
            .iter()
            .filter(|(_, ts)| {
                ts.iter()
                    .any(|t| want.iter().any(|w| self.is_subtype(t, w)))
            })
            .map(|(n, _)| *n)
            .collect()
    }

    /// Groups the axioms by stratum (negative dependencies go to a lower stratum).
    fn strata(&self) -> Vec<Vec<usize>> {
        let axioms = &self.input.domain.axioms;
        let derived: BTreeSet<&str> = axioms.iter().map(|a| a.head.name.as_str()).collect();
        let mut level: BTreeMap<&str, usize> = derived.iter().map(|d| (*d, 0)).collect();
        for _ in 0..=derived.len() {
            let mut changed = false;
            for a in axioms {
                let mut deps = Vec::new();
                polar_preds(&a.body, true, &mut deps);
                for (p, pos) in deps {
                    if let Some(&lp) = level.get(p) {
                        let need = lp + usize::from(!pos);
                        let lh = level[a.head.name.as_str()];
                        if need > lh {
                            level.insert(a.head.name.as_str(), need);
                            changed = true;
                        }
                    }
                }
            }
            if !changed {
                break;
            }
        }
        let max = level.values().copied().max().unwrap_or(0);
        (0..=max)
            .map(|s| {
                (0..axioms.len())
                    .filter(|&i| level[axioms[i].head.name.as_str()] == s)
                    .collect()
            })
            .collect()
    }

    /// Adds the derived atoms of `base` (a fixpoint per stratum).
    fn close(&self, base: &State) -> State {
        let mut state = base.clone();
        for stratum in &self.derived_strata {
            loop {
                let mut new = Vec::new();
                for &i in stratum {
                    let ax = &self.input.domain.axioms[i];
                    let vars: Vec<(String, Vec<String>)> = ax
                        .head
                        .params
                        .iter()
                        .map(|p| (p.name.clone(), p.types.clone()))
                        .collect();
                    let mut env = Env::new();
                    self.bindings(&vars, &ax.body, &state, &mut env, &mut |env| {
                        let args = ax
                            .head
                            .params
                            .iter()
                            .map(|p| lookup(env, &p.name).to_string())
                            .collect();
                        let atom = (ax.head.name.clone(), args);
                        if !state.contains(&atom) {
                            new.push(atom);
                        }
                    });
                }
                if new.is_empty() {
                    break;
                }
                state.extend(new);
            }
        }
        state
    }

    /// Calls `f` for every binding of `vars` (given `env`) under which `body` holds.
    fn bindings(
        &self,
        vars: &[(String, Vec<String>)],
        body: &Formula,
        state: &State,
        env: &mut Env,
        f: &mut dyn FnMut(&Env),
    ) {
        let Some(((name, types), rest)) = vars.split_first() else {
            if self.holds(body, state, env) {
                f(env);
            }
            return;
        };
        for o in self.candidates(name, types, body, state, env) {
            env.push((name.clone(), o.to_string()));
            self.bindings(rest, body, state, env, f);
            env.pop();
        }
    }

    /// Values `var` can take for `body` to hold: taken from a positive conjunct mentioning it
    /// when there is one (a necessary condition), otherwise all objects of its type.
    fn candidates(
        &self,
        var: &str,
        types: &[String],
        body: &Formula,
        state: &State,
        env: &Env,
    ) -> Vec<String> {
        let typed = |v: &Vec<String>| -> Vec<String> {
            v.iter()
                .filter(|o| self.has_type(o, types))
                .cloned()
                .collect()
        };
        if let Some((pred, args)) = find_conjunct(body, var) {
            let mut out = BTreeSet::new();
            'atoms: for (p, vals) in state.range((pred.to_string(), Vec::new())..) {
                if p != pred {
                    break;
                }
                if vals.len() != args.len() {
                    continue;
                }
                let mut found = None;
                for (t, v) in args.iter().zip(vals) {
                    match t {
                        Term::Var(x) if x == var => {
                            if found.as_ref().is_some_and(|f| f != v) {
                                continue 'atoms;
                            }
                            found = Some(v.clone());
                        }
                        Term::Var(x) => {
                            if let Some(b) = try_lookup(env, x) {
                                if b != v {
                                    continue 'atoms;
                                }
                            }
                        }
                        Term::Const(c) => {
                            if c != v {
                                continue 'atoms;
                            }
                        }
                    }
                }
                if let Some(v) = found {
                    out.insert(v);
                }
            }
            return typed(&out.into_iter().collect());
        }
        self.objects_of(types)
            .into_iter()
            .map(str::to_string)
            .collect()
    }

    fn term(&self, t: &Term, env: &Env) -> String {
        match t {
            Term::Var(v) => lookup(env, v).to_string(),
            Term::Const(c) => c.clone(),
        }
    }

    fn holds(&self, f: &Formula, state: &State, env: &mut Env) -> bool {
        match f {
            Formula::True => true,
            Formula::Atom(a) => {
                let args = a.args.iter().map(|t| self.term(t, env)).collect();
                state.contains(&(a.pred.clone(), args))
            }
            Formula::Eq(a, b, _) => self.term(a, env) == self.term(b, env),
            Formula::Not(g) => !self.holds(g, state, env),
            Formula::And(gs) => gs.iter().all(|g| self.holds(g, state, env)),
            Formula::Or(gs) => gs.iter().any(|g| self.holds(g, state, env)),
            Formula::Imply(a, b) => !self.holds(a, state, env) || self.holds(b, state, env),
            Formula::Exists(vars, g) => {
                let vars: Vec<(String, Vec<String>)> = vars
                    .iter()
                    .map(|v| (v.name.clone(), v.types.clone()))
                    .collect();
                let mut found = false;
                self.bindings(&vars, g, state, env, &mut |_| found = true);
                found
            }
            Formula::Forall(vars, g) => {
                let vars: Vec<(String, Vec<String>)> = vars
                    .iter()
                    .map(|v| (v.name.clone(), v.types.clone()))
                    .collect();
                self.forall(&vars, g, state, env)
            }
        }
    }

    fn forall(
        &self,
        vars: &[(String, Vec<String>)],
        g: &Formula,
        state: &State,
        env: &mut Env,
    ) -> bool {
        let Some(((name, types), rest)) = vars.split_first() else {
            return self.holds(g, state, env);
        };
        for o in self.objects_of(types) {
            env.push((name.clone(), o.to_string()));
            let ok = self.forall(rest, g, state, env);
            env.pop();
            if !ok {
                return false;
            }
        }
        true
    }

    /// Collects the effect atoms and costs of an effect, conditions read in the closed state.
    fn effects(&self, e: &Effect, state: &State, env: &mut Env, acc: &mut EffectAcc) {
        match e {
            Effect::Add(a) => acc.adds.push((
                a.pred.clone(),
                a.args.iter().map(|t| self.term(t, env)).collect(),
            )),
            Effect::Del(a) => acc.dels.push((
                a.pred.clone(),
                a.args.iter().map(|t| self.term(t, env)).collect(),
            )),
            Effect::And(es) => {
                for e in es {
                    self.effects(e, state, env, acc);
                }
            }
            Effect::When(c, e) => {
                if self.holds(c, state, env) {
                    self.effects(e, state, env, acc);
                }
            }
            Effect::Forall(vars, e) => {
                let vars: Vec<(String, Vec<String>)> = vars
                    .iter()
                    .map(|v| (v.name.clone(), v.types.clone()))
                    .collect();
                self.forall_effects(&vars, e, state, env, acc);
            }
            Effect::IncreaseCost(NumExpr::Const(c), _) => acc.cost += c,
            Effect::IncreaseCost(NumExpr::Func(f), _) => acc.cost_terms.push((
                f.name.clone(),
                f.args.iter().map(|t| self.term(t, env)).collect(),
            )),
        }
    }

    fn forall_effects(
        &self,
        vars: &[(String, Vec<String>)],
        e: &Effect,
        state: &State,
        env: &mut Env,
        acc: &mut EffectAcc,
    ) {
        let Some(((name, types), rest)) = vars.split_first() else {
            self.effects(e, state, env, acc);
            return;
        };
        for o in self.objects_of(types) {
            env.push((name.clone(), o.to_string()));
            self.forall_effects(rest, e, state, env, acc);
            env.pop();
        }
    }
}

/// What one step's effect does.
#[derive(Default)]
struct EffectAcc {
    adds: Vec<StrAtom>,
    dels: Vec<StrAtom>,
    cost_terms: Vec<StrAtom>,
    cost: f64,
}

fn lookup<'e>(env: &'e Env, var: &'e str) -> &'e str {
    try_lookup(env, var).unwrap_or(var)
}

fn try_lookup<'e>(env: &'e Env, var: &str) -> Option<&'e str> {
    env.iter()
        .rev()
        .find(|(n, _)| n == var)
        .map(|(_, v)| v.as_str())
}

/// A positive atom mentioning `var` that must hold for `f` to hold (searched through `and`
/// and `exists`, which do not change polarity).
fn find_conjunct<'f>(f: &'f Formula, var: &str) -> Option<(&'f str, &'f [Term])> {
    match f {
        Formula::Atom(a) => a
            .args
            .iter()
            .any(|t| matches!(t, Term::Var(v) if v == var))
            .then_some((a.pred.as_str(), a.args.as_slice())),
        Formula::And(gs) => gs.iter().find_map(|g| find_conjunct(g, var)),
        Formula::Exists(vars, g) => {
            if vars.iter().any(|v| v.name == var) {
                None // shadowed
            } else {
                find_conjunct(g, var)
            }
        }
        _ => None,
    }
}

/// Predicates occurring in `f` with their polarity.
fn polar_preds<'f>(f: &'f Formula, pos: bool, out: &mut Vec<(&'f str, bool)>) {
    match f {
        Formula::Atom(a) => out.push((a.pred.as_str(), pos)),
        Formula::Not(g) => polar_preds(g, !pos, out),
        Formula::And(gs) | Formula::Or(gs) => gs.iter().for_each(|g| polar_preds(g, pos, out)),
        Formula::Imply(a, b) => {
            polar_preds(a, !pos, out);
            polar_preds(b, pos, out);
        }
        Formula::Exists(_, g) | Formula::Forall(_, g) => polar_preds(g, pos, out),
        Formula::True | Formula::Eq(..) => {}
    }
}

/// Validates `plan` from `input.init`; returns the plan's cost.
pub fn validate_plan(
    input: &ValidationInput<'_>,
    plan: &[PlanStep],
) -> Result<ValidationReport, ValidationError> {
    let v = Validator::new(input);
    let (base, total) = run_steps(&v, input, plan)?;
    let state = v.close(&base);
    if !v.holds(input.goal, &state, &mut Env::new()) {
        return Err(ValidationError::GoalFalse);
    }
    Ok(ValidationReport {
        cost: total,
        steps: plan.len(),
    })
}

/// Simulates `plan` from `input.init` by the PDDL semantics, without checking the goal: the
/// atoms true afterwards (derived atoms excluded, sorted) and the plan's cost. Lets a caller
/// explore the state space independently of the planner (the tests do, by breadth-first
/// search).
pub fn simulate_plan(
    input: &ValidationInput<'_>,
    plan: &[PlanStep],
) -> Result<(Vec<StrAtom>, f64), ValidationError> {
    let v = Validator::new(input);
    let (base, total) = run_steps(&v, input, plan)?;
    Ok((base.into_iter().collect(), total))
}

/// Applies the steps of `plan` to `input.init`; returns the final base state and the cost.
fn run_steps(
    v: &Validator<'_>,
    input: &ValidationInput<'_>,
    plan: &[PlanStep],
) -> Result<(State, f64), ValidationError> {
    let mut base: State = input.init.iter().cloned().collect();
    let mut total = 0.0;
    for (step, s) in plan.iter().enumerate() {
        let action = input
            .domain
            .actions
            .iter()
            .find(|a| a.name == s.action)
            .ok_or_else(|| ValidationError::UnknownAction {
                step,
                action: s.action.clone(),
            })?;
        if action.params.len() != s.args.len() {
            return Err(ValidationError::WrongArity {
                step,
                action: s.action.clone(),
                expected: action.params.len(),
                got: s.args.len(),
            });
        }
        let mut env = Env::new();
        for (p, a) in action.params.iter().zip(&s.args) {
            if !v.has_type(a, &p.types) {
                return Err(ValidationError::BadArgument {
                    step,
                    action: s.action.clone(),
                    arg: a.clone(),
                    expected: p.types.join("|"),
                });
            }
            env.push((p.name.clone(), a.clone()));
        }
        let state = v.close(&base);
        if !v.holds(&action.precondition, &state, &mut env) {
            return Err(ValidationError::PreconditionFalse {
                step,
                what: s.to_string(),
            });
        }
        let mut acc = EffectAcc::default();
        v.effects(&action.effect, &state, &mut env, &mut acc);
        let mut cost = acc.cost;
        for (name, args) in acc.cost_terms {
            cost += (input.function_value)(&name, &args).ok_or_else(|| {
                ValidationError::UndefinedCost {
                    step,
                    function: name.clone(),
                    what: s.to_string(),
                }
            })?;
        }
        total += if input.use_costs { cost } else { 1.0 };
        for d in acc.dels {
            base.remove(&d);
        }
        base.extend(acc.adds);
    }
    Ok((base, total))
}
