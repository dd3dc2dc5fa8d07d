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
            _ => Err(format!(
                "unknown heuristic '{s}' (expected blind, max, add or ff)"
            )),
        }
    }
}

const NO_ACTION: u32 = u32::MAX;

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

/// Priority queue over facts: buckets when every cost is a small integer (Dial's
/// algorithm, O(1) per operation), a binary heap otherwise.
#[derive(Clone, Debug)]
enum Queue {
    Buckets {
        buckets: Vec<Vec<FactId>>,
        current: usize,
        used: usize,
    },
    Heap(BinaryHeap<Entry>),
}

impl Queue {
    fn clear(&mut self) {
        match self {
            Queue::Buckets {
                buckets,
                current,
                used,
            } => {
                for b in &mut buckets[..*used] {
                    b.clear();
                }
                *current = 0;
                *used = 0;
            }
            Queue::Heap(h) => h.clear(),
        }
    }

    #[inline]
    fn push(&mut self, c: f64, f: FactId) {
        match self {
            Queue::Buckets { buckets, used, .. } => {
                let i = c as usize;
                if i >= buckets.len() {
                    buckets.resize(i + 1, Vec::new());
                }
                buckets[i].push(f);
                *used = (*used).max(i + 1);
            }
            Queue::Heap(h) => h.push(Entry(c, f)),
        }
    }

    #[inline]
    fn pop(&mut self) -> Option<Entry> {
        match self {
            Queue::Buckets {
                buckets,
                current,
                used,
            } => {
                while *current < *used {
                    if let Some(f) = buckets[*current].pop() {
                        return Some(Entry(*current as f64, f));
                    }
                    *current += 1;
                }
                None
            }
            Queue::Heap(h) => h.pop(),
        }
    }
}

/// Largest integer cost for which the bucket queue is used.
const MAX_BUCKET_COST: f64 = 100_000.0;

/// A heuristic evaluator with its scratch buffers. Unary relaxed operators (one per action
/// effect group, one per axiom) are stored in compressed-row form for cache efficiency.
#[derive(Clone, Debug)]
pub struct Heuristic {
    kind: HeuristicKind,
    /// `pre[pre_start[o]..pre_start[o + 1]]` are operator o's preconditions.
    pre_start: Vec<u32>,
    pre: Vec<FactId>,
    add_start: Vec<u32>,
    add: Vec<FactId>,
    cost: Vec<f64>,
    /// The ground action of each operator, or `NO_ACTION` for an axiom.
    action: Vec<u32>,
    pre_count: Vec<u32>,
    /// `fact_ops[fo_start[f]..fo_start[f + 1]]`: operators with fact f as a precondition.
    fo_start: Vec<u32>,
    fact_ops: Vec<u32>,
    free_ops: Vec<u32>,
    goal: Vec<FactId>,
    is_goal_fact: Vec<bool>,
    min_cost: f64,
    fact_cost: Vec<f64>,
    supporter: Vec<u32>,
    unsat: Vec<u32>,
    op_cost: Vec<f64>,
    queue: Queue,
    marked_fact: Vec<bool>,
    marked_action: Vec<bool>,
    touched_actions: Vec<u32>,
    stack: Vec<FactId>,
}

impl Heuristic {
    /// Builds the relaxed task. With `plus_one`, every action costs its cost + 1 (useful for
    /// greedy search with zero-cost actions).
    pub fn new(task: &Task, kind: HeuristicKind, plus_one: bool) -> Self {
        let adj = |c: f64| if plus_one { c + 1.0 } else { c };
        let (mut pre_start, mut pre, mut add_start, mut add) =
            (vec![0u32], Vec::new(), vec![0u32], Vec::new());
        let (mut cost, mut action) = (Vec::new(), Vec::new());
        let mut push = |p: &[FactId], a: &[FactId], c: f64, act: u32| {
            pre.extend_from_slice(p);
            pre_start.push(pre.len() as u32);
            add.extend_from_slice(a);
            add_start.push(add.len() as u32);
            cost.push(c);
            action.push(act);
        };
        for (i, a) in task.actions.iter().enumerate() {
            if !a.add.is_empty() {
                push(&a.pre_pos, &a.add, adj(a.cost), i as u32);
            }
            for c in &a.cond {
                if c.add.is_empty() {
                    continue;
                }
                let mut p = a.pre_pos.clone();
                p.extend(&c.pos);
                p.sort_unstable();
                p.dedup();
                push(&p, &c.add, adj(a.cost), i as u32);
            }
        }
        for r in &task.axioms.rules {
            push(&r.pos, &[r.head], 0.0, NO_ACTION);
        }
        let n = task.facts.len();
        let n_ops = cost.len();
        let pre_count: Vec<u32> = pre_start.windows(2).map(|w| w[1] - w[0]).collect();
        let mut counts = vec![0u32; n + 1];
        for &f in &pre {
            counts[f as usize + 1] += 1;
        }
        for i in 0..n {
            counts[i + 1] += counts[i];
        }
        let fo_start = counts.clone();
        let mut fill = counts;
        let mut fact_ops = vec![0u32; pre.len()];
        for o in 0..n_ops {
            for &f in &pre[pre_start[o] as usize..pre_start[o + 1] as usize] {
                fact_ops[fill[f as usize] as usize] = o as u32;
                fill[f as usize] += 1;
            }
        }
        let free_ops = (0..n_ops as u32)
            .filter(|&o| pre_count[o as usize] == 0)
            .collect();
        let min_cost = task
            .actions
            .iter()
            .map(|a| adj(a.cost))
            .fold(f64::INFINITY, f64::min);
        // Integer costs keep every h value an integer (sums and maxima of integers), so a
        // bucket queue works; cap the total to keep the bucket array small.
        let total: f64 = cost.iter().sum();
        let integral =
            cost.iter().all(|c| c.fract() == 0.0 && *c >= 0.0) && total <= MAX_BUCKET_COST;
        let queue = if integral {
            Queue::Buckets {
                buckets: Vec::new(),
                current: 0,
                used: 0,
            }
        } else {
            Queue::Heap(BinaryHeap::new())
        };
        let mut goal = task.goal_pos.clone();
        goal.sort_unstable();
        goal.dedup();
        let mut is_goal_fact = vec![false; n];
        for &g in &goal {
            is_goal_fact[g as usize] = true;
        }
        Heuristic {
            kind,
            pre_start,
            pre,
            add_start,
            add,
            cost,
            action,
            pre_count,
            fo_start,
            fact_ops,
            free_ops,
            goal,
            is_goal_fact,
            min_cost: if min_cost.is_finite() { min_cost } else { 0.0 },
            fact_cost: vec![f64::INFINITY; n],
            supporter: vec![NO_ACTION; n],
            unsat: vec![0; n_ops],
            op_cost: vec![0.0; n_ops],
            queue,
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
    pub fn eval(
        &mut self,
        task: &Task,
        state: &[u64],
        helpful: Option<&mut Vec<u32>>,
    ) -> Option<f64> {
        if self.kind == HeuristicKind::Blind {
            return Some(if task.is_goal(state) {
                0.0
            } else {
                self.min_cost
            });
        }
        if !task.goal_reachable {
            return None;
        }
        let additive = self.kind != HeuristicKind::Max;
        let track = self.kind == HeuristicKind::FF;
        self.fact_cost.fill(f64::INFINITY);
        if track {
            self.supporter.fill(NO_ACTION);
        }
        self.op_cost.fill(0.0);
        self.unsat.copy_from_slice(&self.pre_count);
        self.queue.clear();
        for f in bitset::ones(state) {
            if (f as usize) < self.fact_cost.len() {
                self.fact_cost[f as usize] = 0.0;
                self.queue.push(0.0, f);
            }
        }
        let Heuristic {
            pre_start,
            add_start,
            add,
            cost,
            fo_start,
            fact_ops,
            free_ops,
            goal,
            is_goal_fact,
            fact_cost,
            supporter,
            unsat,
            op_cost,
            queue,
            ..
        } = self;
        let _ = pre_start;
        let trigger = |op: usize,
                       fact_cost: &mut [f64],
                       supporter: &mut [u32],
                       queue: &mut Queue,
                       op_cost: &[f64]| {
            let nc = op_cost[op] + cost[op];
            for &f in &add[add_start[op] as usize..add_start[op + 1] as usize] {
                if nc < fact_cost[f as usize] {
                    fact_cost[f as usize] = nc;
                    if track {
                        supporter[f as usize] = op as u32;
                    }
                    queue.push(nc, f);
                }
            }
        };
        for &op in free_ops.iter() {
            trigger(op as usize, fact_cost, supporter, queue, op_cost);
        }
        // Stop once every goal fact is settled: later facts cannot change the value.
        let mut goals_left = goal
            .iter()
            .filter(|&&g| fact_cost[g as usize] > 0.0)
            .count();
        if goals_left == 0 {
            return Some(0.0);
        }
        while let Some(Entry(c, f)) = queue.pop() {
            if c > fact_cost[f as usize] {
                continue;
            }
            if c > 0.0 && is_goal_fact[f as usize] {
                goals_left -= 1;
                if goals_left == 0 {
                    break;
                }
            }
            for &op in &fact_ops[fo_start[f as usize] as usize..fo_start[f as usize + 1] as usize] {
                let op = op as usize;
                if additive {
                    op_cost[op] += c;
                } else if c > op_cost[op] {
                    op_cost[op] = c;
                }
                unsat[op] -= 1;
                if unsat[op] == 0 {
                    trigger(op, fact_cost, supporter, queue, op_cost);
                }
            }
        }
        let mut h = 0.0f64;
        for &g in goal.iter() {
            let c = fact_cost[g as usize];
            if !c.is_finite() {
                return None;
            }
            h = if additive { h + c } else { h.max(c) };
        }
        if track {
            h = self.relaxed_plan(task, state, helpful);
        }
        Some(h)
    }

    /// Extracts the relaxed plan from the supporters; returns its cost.
    fn relaxed_plan(
        &mut self,
        task: &Task,
        state: &[u64],
        mut helpful: Option<&mut Vec<u32>>,
    ) -> f64 {
        self.marked_fact.fill(false);
        for &a in &self.touched_actions {
            self.marked_action[a as usize] = false;
        }
        self.touched_actions.clear();
        self.stack.clear();
        self.stack.extend_from_slice(&self.goal);
        let mut total = 0.0;
        while let Some(f) = self.stack.pop() {
            if self.marked_fact[f as usize] || bitset::get(state, f) {
                continue;
            }
            self.marked_fact[f as usize] = true;
            let op = self.supporter[f as usize];
            if op == NO_ACTION {
                continue;
            }
            let op = op as usize;
            let pre = &self.pre[self.pre_start[op] as usize..self.pre_start[op + 1] as usize];
            let act = self.action[op];
            if act != NO_ACTION && !self.marked_action[act as usize] {
                self.marked_action[act as usize] = true;
                self.touched_actions.push(act);
                total += self.cost[op];
                if let Some(h) = helpful.as_deref_mut() {
                    if pre.iter().all(|&p| bitset::get(state, p))
                        && task.applicable(state, act as usize)
                    {
                        h.push(act);
                    }
                }
            }
            self.stack.extend_from_slice(pre);
        }
        total
    }
}
