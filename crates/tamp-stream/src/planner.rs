//! Classical planning on plain PDDL: parse, check, normalise, ground, search, and turn the
//! result into a [`Plan`] that the independent validator can check.

use crate::error::Error;
use crate::ground::{ground, GroundOptions, StaticCosts, Task};
use crate::model::{check_domain, check_problem, DomainModel, ProblemModel};
use crate::normalize::normalize;
use crate::pddl::{parse_domain, parse_problem};
use crate::search::{search, Limit, SearchOptions, SearchStats, SearchStatus};
use crate::validate::{
    validate_plan, PlanStep, ValidationError, ValidationInput, ValidationReport,
};
use std::time::Instant;

/// A sequential plan with its cost.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// Steps in order.
    pub steps: Vec<PlanStep>,
    /// Total cost (the number of steps when the problem has no metric).
    pub cost: f64,
}

impl std::fmt::Display for Plan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for s in &self.steps {
            writeln!(f, "{s}")?;
        }
        write!(f, "; cost = {} ({} steps)", self.cost, self.steps.len())
    }
}

/// How planning ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome<P> {
    /// A plan was found.
    Solved(P),
    /// The problem has no solution (proved by exhausting the search space, or by
    /// reachability analysis).
    Unsolvable,
    /// No plan was found before a limit was hit; the problem may still be solvable.
    LimitReached(Limit),
}

impl<P> Outcome<P> {
    /// The plan, if solved.
    pub fn plan(&self) -> Option<&P> {
        match self {
            Outcome::Solved(p) => Some(p),
            _ => None,
        }
    }

    /// A one-line description of an unsuccessful outcome.
    pub fn describe(&self) -> String {
        match self {
            Outcome::Solved(_) => "solved".to_string(),
            Outcome::Unsolvable => "proved unsolvable".to_string(),
            Outcome::LimitReached(l) => format!("no plan found within the {l}"),
        }
    }
}

/// Size and time of grounding.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GroundStats {
    /// State variables (fluent and derived atoms).
    pub facts: usize,
    /// Ground actions.
    pub actions: usize,
    /// Ground axioms.
    pub axioms: usize,
    /// Seconds spent normalising and grounding.
    pub seconds: f64,
}

impl GroundStats {
    /// Statistics of a grounded task.
    pub fn of(task: &Task, seconds: f64) -> Self {
        GroundStats {
            facts: task.facts.len(),
            actions: task.actions.len(),
            axioms: task.axioms.rules.len(),
            seconds,
        }
    }
}

/// The result of [`PddlTask::solve`].
#[derive(Clone, Debug, PartialEq)]
pub struct PddlSolution {
    /// Plan or reason for failure.
    pub outcome: Outcome<Plan>,
    /// Grounding statistics.
    pub ground: GroundStats,
    /// Search statistics.
    pub search: SearchStats,
}

/// A checked PDDL domain and problem.
#[derive(Clone, Debug)]
pub struct PddlTask {
    /// The domain.
    pub domain: DomainModel,
    /// The problem.
    pub problem: ProblemModel,
}

impl PddlTask {
    /// Parses and checks a domain and a problem.
    pub fn parse(domain_src: &str, problem_src: &str) -> Result<Self, Error> {
        let mut domain = check_domain(parse_domain(domain_src)?, &[])?;
        let problem = check_problem(&mut domain, parse_problem(problem_src)?)?;
        Ok(PddlTask { domain, problem })
    }

    /// Normalises and grounds the task.
    pub fn ground(&self, opts: &GroundOptions) -> Result<Task, Error> {
        let normal = normalize(&self.domain, &self.problem.universe, &self.problem.ast.goal)?;
        let mut costs = StaticCosts(&self.problem.func_values);
        ground(
            &self.domain,
            &self.problem.universe,
            &self.problem.init,
            &normal,
            self.problem.use_costs,
            &mut costs,
            opts,
        )
    }

    /// Grounds and searches.
    pub fn solve(&self, opts: &SearchOptions) -> Result<PddlSolution, Error> {
        let t0 = Instant::now();
        let task = self.ground(&GroundOptions::default())?;
        let gstats = GroundStats::of(&task, t0.elapsed().as_secs_f64());
        let result = search(&task, opts, None);
        let outcome = match result.status {
            SearchStatus::Solved { actions, cost } => Outcome::Solved(Plan {
                steps: actions.iter().map(|&a| self.step(&task, a)).collect(),
                cost,
            }),
            SearchStatus::Unsolvable => Outcome::Unsolvable,
            SearchStatus::LimitReached(l) => Outcome::LimitReached(l),
        };
        Ok(PddlSolution {
            outcome,
            ground: gstats,
            search: result.stats,
        })
    }

    /// The plan step of ground action `a`.
    pub fn step(&self, task: &Task, a: u32) -> PlanStep {
        let act = &task.actions[a as usize];
        PlanStep {
            action: self.domain.ast.actions[act.action as usize].name.clone(),
            args: act
                .args
                .iter()
                .map(|&o| self.problem.universe.name(o).to_string())
                .collect(),
        }
    }

    /// Checks a plan with the independent validator.
    pub fn validate(&self, plan: &[PlanStep]) -> Result<ValidationReport, ValidationError> {
        let u = &self.problem.universe;
        let objects: Vec<(String, Vec<String>)> = (0..u.len() as u32)
            .map(|o| {
                let types = u
                    .declared_types(o)
                    .iter()
                    .map(|&t| self.domain.types.name(t).to_string())
                    .collect();
                (u.name(o).to_string(), types)
            })
            .collect();
        let init: Vec<(String, Vec<String>)> = self
            .problem
            .init
            .iter()
            .map(|a| {
                (
                    self.domain.preds[a.pred as usize].name.clone(),
                    a.args.iter().map(|&o| u.name(o).to_string()).collect(),
                )
            })
            .collect();
        let fv = |name: &str, args: &[String]| -> Option<f64> {
            let f = self.domain.func(name)?;
            let ids: Option<Box<[u32]>> = args.iter().map(|a| u.get(a)).collect();
            self.problem.func_values.get(&(f, ids?)).copied()
        };
        let input = ValidationInput {
            domain: &self.domain.ast,
            objects: &objects,
            init: &init,
            goal: &self.problem.ast.goal,
            use_costs: self.problem.use_costs,
            function_value: &fv,
        };
        validate_plan(&input, plan)
    }
}

/// Parses, grounds and solves plain PDDL in one call.
pub fn solve_pddl(
    domain_src: &str,
    problem_src: &str,
    opts: &SearchOptions,
) -> Result<PddlSolution, Error> {
    PddlTask::parse(domain_src, problem_src)?.solve(opts)
}
