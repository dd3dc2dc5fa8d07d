//! The search loops: greedy best-first (eager or lazy, optionally with a preferred-operator
//! queue as in Fast Downward's "boosted" dual queue) and (weighted) A* with reopening.

use super::registry::{StateRegistry, SuccessorGenerator};
use super::{
    Heuristic, HeuristicKind, Limit, SearchOptions, SearchResult, SearchStats, SearchStatus,
};
use crate::ground::Task;
use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::time::Instant;

const NONE: u32 = u32::MAX;
/// Expansions taken from the preferred queue after each heuristic improvement.
const BOOST: u32 = 1000;

/// An open-list entry ordered by (key, secondary, insertion counter), smallest first.
#[derive(Clone, Copy, Debug)]
struct Item {
    key: f64,
    second: f64,
    tie: u64,
    a: u32,
    b: u32,
}
impl PartialEq for Item {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Item {}
impl PartialOrd for Item {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Item {
    fn cmp(&self, o: &Self) -> Ordering {
        o.key
            .total_cmp(&self.key)
            .then_with(|| o.second.total_cmp(&self.second))
            .then_with(|| o.tie.cmp(&self.tie))
    }
}

/// Per-state search data.
struct Nodes {
    parent: Vec<u32>,
    action: Vec<u32>,
    g: Vec<f64>,
    closed: Vec<bool>,
}

impl Nodes {
    fn new() -> Self {
        Nodes {
            parent: Vec::new(),
            action: Vec::new(),
            g: Vec::new(),
            closed: Vec::new(),
        }
    }
    fn push(&mut self, parent: u32, action: u32, g: f64) {
        self.parent.push(parent);
        self.action.push(action);
        self.g.push(g);
        self.closed.push(false);
    }
    fn plan(&self, mut id: u32) -> Vec<u32> {
        let mut out = Vec::new();
        while self.parent[id as usize] != NONE {
            out.push(self.action[id as usize]);
            id = self.parent[id as usize];
        }
        out.reverse();
        out
    }
}

fn solved(task: &Task, nodes: &Nodes, id: u32, stats: SearchStats) -> SearchResult {
    let actions = nodes.plan(id);
    let cost = actions.iter().map(|&a| task.actions[a as usize].cost).sum();
    SearchResult {
        status: SearchStatus::Solved { actions, cost },
        stats,
    }
}

fn stop(limit: Limit, stats: SearchStats) -> SearchResult {
    SearchResult {
        status: SearchStatus::LimitReached(limit),
        stats,
    }
}

fn over_limit(
    stats: &SearchStats,
    opts: &SearchOptions,
    deadline: Option<Instant>,
) -> Option<Limit> {
    if stats.expanded >= opts.max_expansions {
        return Some(Limit::Expansions);
    }
    if stats.expanded % 64 == 0 {
        if let Some(d) = deadline {
            if Instant::now() >= d {
                return Some(Limit::Time);
            }
        }
    }
    None
}

/// Two open lists (all successors / preferred successors) with boosted alternation.
struct DualOpen {
    all: BinaryHeap<Item>,
    pref: BinaryHeap<Item>,
    use_pref: bool,
    boost: u32,
    turn: bool,
}

impl DualOpen {
    fn pop(&mut self) -> Option<Item> {
        if self.use_pref
            && !self.pref.is_empty()
            && (self.boost > 0 || self.turn || self.all.is_empty())
        {
            self.boost = self.boost.saturating_sub(1);
            self.turn = false;
            return self.pref.pop();
        }
        self.turn = true;
        self.all.pop().or_else(|| self.pref.pop())
    }
}

/// Greedy best-first search.
pub fn gbfs(task: &Task, opts: &SearchOptions, deadline: Option<Instant>) -> SearchResult {
    let use_pref = opts.helpful_actions && opts.heuristic == HeuristicKind::FF;
    let mut h = Heuristic::new(task, opts.heuristic, task.use_costs);
    let mut reg = StateRegistry::new(task.words());
    let succ_gen = SuccessorGenerator::new(task);
    let mut nodes = Nodes::new();
    let mut stats = SearchStats::default();
    let mut helpful_of: Vec<Vec<u32>> = Vec::new();
    let mut open = DualOpen {
        all: BinaryHeap::new(),
        pref: BinaryHeap::new(),
        use_pref,
        boost: 0,
        turn: false,
    };
    let mut tie = 0u64;
    let (mut applicable, mut buf, mut counters, mut helpful) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());

    let (root, _) = reg.insert(&task.init);
    nodes.push(NONE, NONE, 0.0);
    if task.is_goal(&task.init) {
        return solved(task, &nodes, root, stats);
    }
    stats.evaluated += 1;
    let Some(h0) = h.eval(task, &task.init, use_pref.then_some(&mut helpful)) else {
        return SearchResult {
            status: SearchStatus::Unsolvable,
            stats,
        };
    };
    helpful.sort_unstable();
    let mut best_h = h0;
    if opts.lazy {
        // Lazy: entries are (parent, action), keyed by the parent's value.
        let expand = |id: u32,
                      hv: f64,
                      helpful: &[u32],
                      open: &mut DualOpen,
                      reg: &StateRegistry,
                      applicable: &mut Vec<u32>,
                      tie: &mut u64| {
            succ_gen.applicable(task, reg.get(id), applicable);
            for &a in applicable.iter() {
                let preferred = helpful.binary_search(&a).is_ok();
                // Preferred successors go first within the same value.
                let item = Item {
                    key: hv,
                    second: if preferred { 0.0 } else { 1.0 },
                    tie: *tie,
                    a: id,
                    b: a,
                };
                *tie += 1;
                open.all.push(item);
                if preferred && open.use_pref {
                    open.pref.push(item);
                }
            }
        };
        stats.expanded += 1;
        expand(
            root,
            h0,
            &helpful,
            &mut open,
            &reg,
            &mut applicable,
            &mut tie,
        );
        while let Some(item) = open.pop() {
            if let Some(l) = over_limit(&stats, opts, deadline) {
                return stop(l, stats);
            }
            let (parent, a) = (item.a, item.b);
            let state = reg.get(parent).to_vec();
            task.apply(&state, a as usize, &mut buf, &mut counters);
            let (id, new) = reg.insert(&buf);
            if !new {
                continue;
            }
            let g = nodes.g[parent as usize] + task.actions[a as usize].cost;
            nodes.push(parent, a, g);
            stats.generated += 1;
            if task.is_goal(&buf) {
                return solved(task, &nodes, id, stats);
            }
            helpful.clear();
            stats.evaluated += 1;
            let Some(hv) = h.eval(task, &buf, use_pref.then_some(&mut helpful)) else {
                continue;
            };
            helpful.sort_unstable();
            if hv < best_h {
                best_h = hv;
                open.boost += BOOST;
            }
            stats.expanded += 1;
            expand(id, hv, &helpful, &mut open, &reg, &mut applicable, &mut tie);
        }
    } else {
        helpful_of.push(helpful.clone());
        open.all.push(Item {
            key: h0,
            second: 0.0,
            tie,
            a: root,
            b: 0,
        });
        while let Some(item) = open.pop() {
            let id = item.a;
            if nodes.closed[id as usize] {
                continue;
            }
            nodes.closed[id as usize] = true;
            if let Some(l) = over_limit(&stats, opts, deadline) {
                return stop(l, stats);
            }
            stats.expanded += 1;
            let state = reg.get(id).to_vec();
            succ_gen.applicable(task, &state, &mut applicable);
            let parent_helpful = std::mem::take(&mut helpful_of[id as usize]);
            for &a in &applicable {
                task.apply(&state, a as usize, &mut buf, &mut counters);
                let (sid, new) = reg.insert(&buf);
                if !new {
                    continue;
                }
                let g = nodes.g[id as usize] + task.actions[a as usize].cost;
                nodes.push(id, a, g);
                helpful_of.push(Vec::new());
                stats.generated += 1;
                if task.is_goal(&buf) {
                    return solved(task, &nodes, sid, stats);
                }
                helpful.clear();
                stats.evaluated += 1;
                let Some(hv) = h.eval(task, &buf, use_pref.then_some(&mut helpful)) else {
                    nodes.closed[sid as usize] = true;
                    continue;
                };
                helpful.sort_unstable();
                helpful_of[sid as usize] = helpful.clone();
                tie += 1;
                let it = Item {
                    key: hv,
                    second: 0.0,
                    tie,
                    a: sid,
                    b: 0,
                };
                open.all.push(it);
                if use_pref && parent_helpful.binary_search(&a).is_ok() {
                    open.pref.push(it);
                }
                if hv < best_h {
                    best_h = hv;
                    open.boost += BOOST;
                }
            }
        }
    }
    SearchResult {
        status: SearchStatus::Unsolvable,
        stats,
    }
}

/// A* (weight 1) or weighted A* with reopening of closed states when a cheaper path appears.
pub fn astar(
    task: &Task,
    opts: &SearchOptions,
    weight: f64,
    deadline: Option<Instant>,
) -> SearchResult {
    let mut h = Heuristic::new(task, opts.heuristic, false);
    let mut reg = StateRegistry::new(task.words());
    let succ_gen = SuccessorGenerator::new(task);
    let mut nodes = Nodes::new();
    let mut hval: Vec<f64> = Vec::new();
    let mut stats = SearchStats::default();
    let mut open = BinaryHeap::new();
    let (mut applicable, mut buf, mut counters) = (Vec::new(), Vec::new(), Vec::new());
    let mut tie = 0u64;

    let (root, _) = reg.insert(&task.init);
    nodes.push(NONE, NONE, 0.0);
    stats.evaluated += 1;
    let Some(h0) = h.eval(task, &task.init, None) else {
        return SearchResult {
            status: SearchStatus::Unsolvable,
            stats,
        };
    };
    hval.push(h0);
    open.push(Item {
        key: weight * h0,
        second: h0,
        tie,
        a: root,
        b: 0f64.to_bits() as u32,
    });
    // `b` is unused for A*; the entry's g is re-read from `nodes` and stale entries are
    // detected by comparing keys.
    while let Some(item) = open.pop() {
        let id = item.a;
        let g = nodes.g[id as usize];
        if (g + weight * hval[id as usize] - item.key).abs() > 1e-9 * item.key.abs().max(1.0) {
            continue; // stale entry: a cheaper path was found after it was pushed
        }
        if nodes.closed[id as usize] {
            continue;
        }
        let state = reg.get(id).to_vec();
        if task.is_goal(&state) {
            return solved(task, &nodes, id, stats);
        }
        nodes.closed[id as usize] = true;
        if let Some(l) = over_limit(&stats, opts, deadline) {
            return stop(l, stats);
        }
        stats.expanded += 1;
        succ_gen.applicable(task, &state, &mut applicable);
        for &a in &applicable {
            task.apply(&state, a as usize, &mut buf, &mut counters);
            let ng = g + task.actions[a as usize].cost;
            let (sid, new) = reg.insert(&buf);
            if new {
                nodes.push(id, a, ng);
                stats.generated += 1;
                stats.evaluated += 1;
                match h.eval(task, &buf, None) {
                    Some(hv) => hval.push(hv),
                    None => {
                        hval.push(f64::INFINITY);
                        nodes.closed[sid as usize] = true;
                        continue;
                    }
                }
            } else {
                let s = sid as usize;
                if !hval[s].is_finite() || ng >= nodes.g[s] - 1e-12 {
                    continue;
                }
                nodes.g[s] = ng;
                nodes.parent[s] = id;
                nodes.action[s] = a;
                nodes.closed[s] = false;
            }
            let hv = hval[sid as usize];
            tie += 1;
            open.push(Item {
                key: ng + weight * hv,
                second: hv,
                tie,
                a: sid,
                b: 0,
            });
        }
    }
    SearchResult {
        status: SearchStatus::Unsolvable,
        stats,
    }
}
