//! Planning with streams (thesis ch. 3 §1.4): a [`TampProblem`] is a PDDL domain and problem
//! plus a stream file; [`solve_incremental`] and [`solve_focused`] solve it with the
//! registered stream implementations.
//!
//! - Incremental (STRIPStream's incremental algorithm): evaluate every stream instance level
//!   by level, ground the facts found so far and search, until a plan appears.
//! - Focused (STRIPStream / PDDLStream focused algorithm with binding): plan with optimistic
//!   placeholder outputs, extract the stream plan the optimistic plan relies on, evaluate only
//!   those streams (binding real values into the skeleton), re-plan with failed instances
//!   disabled; level limits grow when the optimistic problem is unsolvable.
//! - Adaptive: focused, plus a share of the time spent evaluating the cheapest pending
//!   instances eagerly (PDDLStream's adaptive idea of balancing optimistic planning and
//!   stream evaluation).

mod engine;
mod focused;
mod incremental;
mod optimistic;

pub use engine::Evidence;
pub use focused::{solve_adaptive, solve_focused, FocusedOptions};
pub use incremental::{solve_incremental, IncrementalOptions};

use crate::error::{Error, ModelError, StreamError};
use crate::model::{check_domain, check_problem, DomainModel, ProblemModel};
use crate::pddl::ast::Signature;
use crate::pddl::{parse_domain, parse_problem, parse_streams, Pos};
use crate::planner::Outcome;
use crate::stream::{check_streams, FunctionInfo, StreamInfo, StreamRegistry, StreamStats, Value};
use crate::validate::{
    validate_plan, PlanStep, ValidationError, ValidationInput, ValidationReport,
};

/// A planning problem with streams.
#[derive(Clone, Debug)]
pub struct TampProblem {
    /// The domain (stream cost functions included).
    pub domain: DomainModel,
    /// The problem.
    pub problem: ProblemModel,
    /// Checked stream declarations.
    pub streams: Vec<StreamInfo>,
    /// Checked cost-function declarations.
    pub functions: Vec<FunctionInfo>,
    /// Value of each problem object (a symbol unless set with [`TampProblem::set_value`]).
    pub values: Vec<Value>,
}

impl TampProblem {
    /// Parses and checks a domain, a stream file and a problem.
    pub fn parse(domain_src: &str, stream_src: &str, problem_src: &str) -> Result<Self, Error> {
        let file = parse_streams(stream_src)?;
        let sigs: Vec<Signature> = file.functions.iter().map(|f| f.head.clone()).collect();
        let mut domain = check_domain(parse_domain(domain_src)?, &sigs)?;
        let problem = check_problem(&mut domain, parse_problem(problem_src)?)?;
        let (streams, functions) =
            check_streams(&domain, &problem.universe, &file, &problem.ast.goal)?;
        let values = (0..problem.universe.len() as u32)
            .map(|o| Value::sym(problem.universe.name(o)))
            .collect();
        Ok(TampProblem {
            domain,
            problem,
            streams,
            functions,
            values,
        })
    }

    /// Binds a continuous value to a problem object (a pose, a configuration, ...).
    pub fn set_value(&mut self, object: &str, value: Value) -> Result<(), Error> {
        let o = self
            .problem
            .universe
            .get(&object.to_lowercase())
            .ok_or_else(|| ModelError::UndefinedObject {
                name: object.to_string(),
                pos: Pos::default(),
            })?;
        if let Value::Real(v) = &value {
            if v.iter().any(|x| !x.is_finite()) {
                return Err(Error::BadOption {
                    name: "value",
                    value: format!("{object} = {v:?}"),
                    why: "values must be finite",
                });
            }
        }
        self.values[o as usize] = value;
        Ok(())
    }

    /// Checks that the registry implements exactly the declared streams and functions.
    pub fn check_registry(&self, reg: &StreamRegistry) -> Result<(), StreamError> {
        for s in &self.streams {
            if !reg.streams.contains_key(&s.decl.name) {
                return Err(StreamError::NotRegistered {
                    name: s.decl.name.clone(),
                });
            }
        }
        for f in &self.functions {
            if !reg.costs.contains_key(&f.name) {
                return Err(StreamError::NotRegistered {
                    name: f.name.clone(),
                });
            }
        }
        for name in reg.streams.keys() {
            if !self.streams.iter().any(|s| &s.decl.name == name) {
                return Err(StreamError::NotDeclared { name: name.clone() });
            }
        }
        for name in reg.costs.keys() {
            if !self.functions.iter().any(|f| &f.name == name) {
                return Err(StreamError::NotDeclared { name: name.clone() });
            }
        }
        Ok(())
    }
}

/// One step of a plan with streams: the action, its object arguments and their values.
#[derive(Clone, Debug, PartialEq)]
pub struct TampStep {
    /// Action name and object names.
    pub step: PlanStep,
    /// The values of the arguments.
    pub values: Vec<Value>,
}

/// A plan with streams.
#[derive(Clone, Debug, PartialEq)]
pub struct TampPlan {
    /// Steps.
    pub steps: Vec<TampStep>,
    /// Total cost.
    pub cost: f64,
}

impl TampPlan {
    /// The action names in order.
    pub fn action_names(&self) -> Vec<&str> {
        self.steps.iter().map(|s| s.step.action.as_str()).collect()
    }
}

impl std::fmt::Display for TampPlan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for s in &self.steps {
            writeln!(f, "{}", s.step)?;
        }
        write!(f, "; cost = {} ({} steps)", self.cost, self.steps.len())
    }
}

/// Counters of a planning run with streams.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunStats {
    /// Stream evaluations (calls), all streams together.
    pub evaluations: u64,
    /// Per-stream statistics, in declaration order.
    pub streams: Vec<(String, StreamStats)>,
    /// Searches run.
    pub searches: u32,
    /// Nodes expanded over all searches.
    pub expanded: u64,
    /// Outer iterations.
    pub iterations: u32,
    /// Stream plans (skeletons) whose binding was attempted (focused).
    pub skeletons: u32,
    /// Resets that re-enabled evaluated instances (focused).
    pub resets: u32,
    /// Final optimistic level limit (focused).
    pub level: u32,
    /// Real objects at the end (problem objects included).
    pub objects: usize,
    /// Real facts at the end.
    pub facts: usize,
    /// Seconds in total.
    pub seconds: f64,
    /// Seconds inside searches.
    pub search_seconds: f64,
    /// Seconds inside streams.
    pub stream_seconds: f64,
}

/// Result of a planning run with streams.
#[derive(Clone, Debug)]
pub struct TampSolution {
    /// The plan or why there is none.
    pub outcome: Outcome<TampPlan>,
    /// Counters.
    pub stats: RunStats,
    /// The facts the plan relies on, for independent validation.
    pub evidence: Evidence,
}

impl TampSolution {
    /// The plan, if solved.
    pub fn plan(&self) -> Option<&TampPlan> {
        self.outcome.plan()
    }

    /// Checks the plan with the independent validator over the certified facts.
    pub fn validate(&self, problem: &TampProblem) -> Result<ValidationReport, ValidationError> {
        let Some(plan) = self.plan() else {
            return Err(ValidationError::GoalFalse);
        };
        let costs = &self.evidence.costs;
        let fv = |name: &str, args: &[String]| -> Option<f64> {
            costs
                .binary_search_by(|((n, a), _)| (n.as_str(), a.as_slice()).cmp(&(name, args)))
                .ok()
                .map(|i| costs[i].1)
        };
        let input = ValidationInput {
            domain: &problem.domain.ast,
            objects: &self.evidence.objects,
            init: &self.evidence.facts,
            goal: &problem.problem.ast.goal,
            use_costs: problem.problem.use_costs,
            function_value: &fv,
        };
        let steps: Vec<PlanStep> = plan.steps.iter().map(|s| s.step.clone()).collect();
        validate_plan(&input, &steps)
    }
}
