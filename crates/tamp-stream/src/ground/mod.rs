//! The grounded task: facts as bit positions, ground actions with conditional effects,
//! ground axioms, and the initial state and goal. Built by [`ground`] with a relaxed
//! reachability analysis, so only actions whose positive preconditions can ever hold appear.

pub mod axioms;
mod instantiate;
pub mod join;

pub use instantiate::{ground, CostOracle, GroundOptions, StaticCosts};

use crate::bitset;
use crate::fxhash::FxMap;
use crate::model::{DomainModel, GroundAtom, ObjId, Universe};
use axioms::AxiomEvaluator;

/// Index of a state variable (a fluent or derived ground atom).
pub type FactId = u32;

/// Name used for the synthetic fact that a compiled (disjunctive or quantified) goal derives.
pub const GOAL_FACT_NAME: &str = "@goal";

/// The part of a ground action that fires only when its condition holds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GroundCondEffect {
    /// Facts that must be true (before the action).
    pub pos: Vec<FactId>,
    /// Facts that must be false.
    pub neg: Vec<FactId>,
    /// Facts added.
    pub add: Vec<FactId>,
    /// Facts deleted.
    pub del: Vec<FactId>,
    /// Static atoms (indices into [`Task::static_atoms`]) the condition relies on.
    pub support: Vec<u32>,
}

/// A ground action.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundAction {
    /// Index of the lifted action in the domain.
    pub action: u32,
    /// Arguments bound to the action's parameters.
    pub args: Box<[ObjId]>,
    /// Facts that must be true.
    pub pre_pos: Vec<FactId>,
    /// Facts that must be false.
    pub pre_neg: Vec<FactId>,
    /// Unconditional adds.
    pub add: Vec<FactId>,
    /// Unconditional deletes.
    pub del: Vec<FactId>,
    /// Conditional effects.
    pub cond: Vec<GroundCondEffect>,
    /// Cost (1 when the problem has no metric).
    pub cost: f64,
    /// Static atoms (indices into [`Task::static_atoms`]) the precondition relies on.
    pub support: Vec<u32>,
}

/// A ground axiom: `head <- pos and not neg`.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundRule {
    /// Derived fact.
    pub head: FactId,
    /// Facts that must be true.
    pub pos: Vec<FactId>,
    /// Facts that must be false.
    pub neg: Vec<FactId>,
    /// Static atoms the body relies on.
    pub support: Vec<u32>,
}

/// A grounded planning task.
#[derive(Clone, Debug)]
pub struct Task {
    /// State variables.
    pub facts: Vec<GroundAtom>,
    /// Index of each state variable.
    pub fact_index: FxMap<GroundAtom, FactId>,
    /// Whether a fact is derived.
    pub is_derived: Vec<bool>,
    /// Ground actions.
    pub actions: Vec<GroundAction>,
    /// Ground axioms and their evaluator.
    pub axioms: AxiomEvaluator,
    /// Initial state (derived facts included).
    pub init: Vec<u64>,
    /// Goal facts that must be true.
    pub goal_pos: Vec<FactId>,
    /// Goal facts that must be false.
    pub goal_neg: Vec<FactId>,
    /// False when reachability analysis shows the goal can never hold.
    pub goal_reachable: bool,
    /// Static atoms referenced by `support` lists.
    pub static_atoms: Vec<GroundAtom>,
    /// Whether action costs count (otherwise every cost is 1).
    pub use_costs: bool,
}

impl Task {
    /// Words per state.
    pub fn words(&self) -> usize {
        bitset::words(self.facts.len())
    }

    /// Whether action `a` is applicable in `state`.
    #[inline]
    pub fn applicable(&self, state: &[u64], a: usize) -> bool {
        let act = &self.actions[a];
        act.pre_pos.iter().all(|&f| bitset::get(state, f))
            && !act.pre_neg.iter().any(|&f| bitset::get(state, f))
    }

    /// Writes the successor of `state` under action `a` into `out` (deletes before adds, then
    /// derived facts recomputed). `counters` is scratch space for the axiom evaluator.
    pub fn apply(&self, state: &[u64], a: usize, out: &mut Vec<u64>, counters: &mut Vec<u32>) {
        let act = &self.actions[a];
        out.clear();
        out.extend_from_slice(state);
        let mut cond_add: Vec<FactId> = Vec::new();
        for c in &act.cond {
            if c.pos.iter().all(|&f| bitset::get(state, f))
                && !c.neg.iter().any(|&f| bitset::get(state, f))
            {
                for &f in &c.del {
                    bitset::clear(out, f);
                }
                cond_add.extend_from_slice(&c.add);
            }
        }
        for &f in &act.del {
            bitset::clear(out, f);
        }
        for &f in act.add.iter().chain(&cond_add) {
            bitset::set(out, f);
        }
        self.axioms.evaluate(out, counters, None);
    }

    /// Whether `state` satisfies the goal.
    pub fn is_goal(&self, state: &[u64]) -> bool {
        self.goal_reachable
            && self.goal_pos.iter().all(|&f| bitset::get(state, f))
            && !self.goal_neg.iter().any(|&f| bitset::get(state, f))
    }

    /// Formats action `a` as `(name arg...)`.
    pub fn action_name(&self, a: usize, dm: &DomainModel, universe: &Universe) -> String {
        let act = &self.actions[a];
        let mut s = format!("({}", dm.ast.actions[act.action as usize].name);
        for &o in act.args.iter() {
            s.push(' ');
            s.push_str(universe.name(o));
        }
        s.push(')');
        s
    }

    /// Formats fact `f`.
    pub fn fact_name(&self, f: FactId, dm: &DomainModel, universe: &Universe) -> String {
        let atom = &self.facts[f as usize];
        let n = dm.preds.len();
        if atom.pred as usize == n {
            return format!("({GOAL_FACT_NAME})");
        }
        if atom.pred as usize > n {
            let mut s = format!("(@aux{}", atom.pred as usize - n - 1);
            for &o in atom.args.iter() {
                s.push(' ');
                s.push_str(universe.name(o));
            }
            s.push(')');
            return s;
        }
        atom.display(dm, universe)
    }
}
