//! Delete-relaxation heuristics: h_max and h_add (Bonet & Geffner 2001) and h_FF (Hoffmann &
//! Nebel 2001) with helpful actions, computed by a generalised Dijkstra over unary operators.
//! Negative preconditions and negative axiom bodies are ignored (a relaxation), so h = inf
//! proves that no plan exists from the state.

use crate::bitset;
use crate::ground::{FactId, Task};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Which heuristic to compute.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HeuristicKind {
    /// 0 at goal states, otherwise the cheapest action cost (uninformed search).
    Blind,
    /// h_max: admissible.
    Max,
    /// h_add: additive, informative, not admissible.
    Add,
    /// h_FF: cost of a relaxed plan extracted from h_add supporters.
    FF,
}

impl std::str::FromStr for HeuristicKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "blind" => Ok(HeuristicKind::Blind),
            "max" | "hmax" => Ok(HeuristicKind::Max),
            "add" | "hadd" => Ok(HeuristicKind::Add),
            "ff" | "hff" => Ok(HeuristicKind::FF),
            _ => Err(format!("unknown heuristic '{s}' (expected blind, max, add or ff)")),
        }
    }
}

const NO_ACTION: u32 = u32::MAX;

/// A unary relaxed operator: an action (or one conditional effect of it) or an axiom.
#[derive(Clone, Debug)]
struct RelOp {
    pre: Vec<FactId>,
    add: Vec<FactId>,
    cost: f64,
    /// The ground action, or `NO_ACTION` for an axiom.
    action: u32,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Entry(f64, FactId);
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Entry {
    // Reversed: BinaryHeap is a max-heap and we want the cheapest fact first.
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0).then_with(|| o.1.cmp(&self.1))
    }
}

/// A heuristic evaluator with its scratch buffers.
#[derive(Clone, Debug)]
pub struct Heuristic {
    kind: HeuristicKind,
    ops: Vec<RelOp>,
    fact_ops: Vec<Vec<u32>>,
    free_ops: Vec<u32>,
    goal: Vec<FactId>,
    is_goal_fact: Vec<bool>,
    min_cost: f64,
    fact_cost: Vec<f64>,
    supporter: Vec<u32>,
    unsat: Vec<u32>,
    op_cost: Vec<f64>,
    heap: BinaryHeap<Entry>,
    marked_fact: Vec<bool>,
    marked_action: Vec<bool>,
    touched_actions: Vec<u32>,
    stack: Vec<FactId>,
}

impl Heuristic {
    /// Builds the relaxed task. With `plus_one`, every action costs its cost + 1 (useful for
    /// greedy search with zero-cost actions).
    pub fn new(task: &Task, kind: HeuristicKind, plus_one: bool) -> Self {
        let mut ops = Vec::new();
        let adj = |c: f64| if plus_one { c + 1.0 } else { c };
        for (i, a) in task.actions.iter().enumerate() {
            if !a.add.is_empty() {
                ops.push(RelOp {
                    pre: a.pre_pos.clone(),
                    add: a.add.clone(),
                    cost: adj(a.cost),
                    action: i as u32,
                });
            }
            for c in &a.cond {
                if c.add.is_empty() {
                    continue;
                }
                let mut pre = a.pre_pos.clone();
                pre.extend(&c.pos);
                pre.sort_unstable();
                pre.dedup();
                ops.push(RelOp {
                    pre,
                    add: c.add.clone(),
                    cost: adj(a.cost),
                    action: i as u32,
                });
            }
        }
        for r in &task.axioms.rules {
            ops.push(RelOp {
                pre: r.pos.clone(),
                add: vec![r.head],
                cost: 0.0,
                action: NO_ACTION,
            });
        }
        let n = task.facts.len();
        let mut fact_ops = vec![Vec::new(); n];
        let mut free_ops = Vec::new();
        for (i, op) in ops.iter().enumerate() {
            if op.pre.is_empty() {
                free_ops.push(i as u32);
            }
            for &f in &op.pre {
                fact_ops[f as usize].push(i as u32);
            }
        }
        let min_cost = task
            .actions
            .iter()
            .map(|a| adj(a.cost))
            .fold(f64::INFINITY, f64::min);
        let n_ops = ops.len();
        let mut goal = task.goal_pos.clone();
        goal.sort_unstable();
        goal.dedup();
        let mut is_goal_fact = vec![false; n];
        for &g in &goal {
            is_goal_fact[g as usize] = true;
        }
        Heuristic {
            kind,
            ops,
            fact_ops,
            free_ops,
            goal,
            is_goal_fact,
            min_cost: if min_cost.is_finite() { min_cost } else { 0.0 },
            fact_cost: vec![f64::INFINITY; n],
            supporter: vec![NO_ACTION; n],
            unsat: vec![0; n_ops],
            op_cost: vec![0.0; n_ops],
            heap: BinaryHeap::new(),
            marked_fact: vec![false; n],
            marked_action: vec![false; task.actions.len()],
            touched_actions: Vec::new(),
            stack: Vec::new(),
        }
    }

    /// The heuristic kind.
    pub fn kind(&self) -> HeuristicKind {
        self.kind
    }

    /// Heuristic value of `state` (`None` for a proven dead end). With `helpful`, the actions
    /// of the relaxed plan applicable in `state` are written to it (h_FF only; other
    /// heuristics leave it empty).
    pub fn eval(&mut self, task: &Task, state: &[u64], helpful: Option<&mut Vec<u32>>) -> Option<f64> {
        if let Some(h) = helpful.as_deref() {
            debug_assert!(h.is_empty());
        }
        if self.kind == HeuristicKind::Blind {
            return Some(if task.is_goal(state) { 0.0 } else { self.min_cost });
        }
        if !task.goal_reachable {
            return None;
        }
        let additive = self.kind != HeuristicKind::Max;
        self.fact_cost.fill(f64::INFINITY);
        self.supporter.fill(NO_ACTION);
        self.op_cost.fill(0.0);
        for (u, op) in self.unsat.iter_mut().zip(&self.ops) {
            *u = op.pre.len() as u32;
        }
        self.heap.clear();
        for f in bitset::ones(state) {
            if (f as usize) < self.fact_cost.len() {
                self.fact_cost[f as usize] = 0.0;
                self.heap.push(Entry(0.0, f));
            }
        }
        for i in 0..self.free_ops.len() {
            let op = self.free_ops[i];
            self.trigger(op);
        }
        // Stop once every goal fact is settled: later facts cannot change the value.
        let mut goals_left = self.goal.iter().filter(|&&g| self.fact_cost[g as usize] > 0.0).count();
        if goals_left == 0 {
            return Some(0.0);
        }
        while let Some(Entry(c, f)) = self.heap.pop() {
            if c > self.fact_cost[f as usize] {
                continue;
            }
            if c > 0.0 && self.is_goal_fact[f as usize] {
                goals_left -= 1;
                if goals_left == 0 {
                    break;
                }
            }
            for k in 0..self.fact_ops[f as usize].len() {
                let op = self.fact_ops[f as usize][k] as usize;
                if additive {
                    self.op_cost[op] += c;
                } else if c > self.op_cost[op] {
                    self.op_cost[op] = c;
                }
                self.unsat[op] -= 1;
                if self.unsat[op] == 0 {
                    self.trigger(op as u32);
                }
            }
        }
        let mut h = 0.0f64;
        for &g in &self.goal {
            let c = self.fact_cost[g as usize];
            if !c.is_finite() {
                return None;
            }
            h = if additive { h + c } else { h.max(c) };
        }
        if self.kind == HeuristicKind::FF {
            h = self.relaxed_plan(task, state, helpful);
        }
        Some(h)
    }

    fn trigger(&mut self, op: u32) {
        let o = &self.ops[op as usize];
        let nc = self.op_cost[op as usize] + o.cost;
        for &f in &o.add {
            if nc < self.fact_cost[f as usize] {
                self.fact_cost[f as usize] = nc;
                self.supporter[f as usize] = op;
                self.heap.push(Entry(nc, f));
            }
        }
    }

    /// Extracts the relaxed plan from the supporters; returns its cost.
    fn relaxed_plan(&mut self, task: &Task, state: &[u64], mut helpful: Option<&mut Vec<u32>>) -> f64 {
        self.marked_fact.fill(false);
        for &a in &self.touched_actions {
            self.marked_action[a as usize] = false;
        }
        self.touched_actions.clear();
        self.stack.clear();
        self.stack.extend_from_slice(&self.goal);
        let mut cost = 0.0;
        while let Some(f) = self.stack.pop() {
            if self.marked_fact[f as usize] || bitset::get(state, f) {
                continue;
            }
            self.marked_fact[f as usize] = true;
            let op = self.supporter[f as usize];
            if op == NO_ACTION {
                continue;
            }
            let o = &self.ops[op as usize];
            if o.action != NO_ACTION && !self.marked_action[o.action as usize] {
                self.marked_action[o.action as usize] = true;
                self.touched_actions.push(o.action);
                cost += o.cost;
                if let Some(h) = helpful.as_deref_mut() {
                    if o.pre.iter().all(|&p| bitset::get(state, p)) && task.applicable(state, o.action as usize) {
                        h.push(o.action);
                    }
                }
            }
            self.stack.extend_from_slice(&o.pre);
        }
        cost
    }
}
