//! Optimistic instantiation for the focused algorithm: every stream instance reachable from
//! the real facts within a level limit is assumed to succeed, with a fresh placeholder object
//! per output (PDDLStream's "unique" optimistic objects). After a search over real plus
//! optimistic facts, the stream plan is the set of optimistic instances that the plan's
//! preconditions (through derived predicates, too) and arguments depend on.

use super::engine::{ground_atom, stream_bindings, Engine};
use crate::bitset;
use crate::fxhash::{FxMap, FxSet};
use crate::ground::join::FactStore;
use crate::ground::{FactId, Task};
use crate::model::{GroundAtom, ObjId, PredId, Universe};

/// A stream instance assumed to succeed.
#[derive(Clone, Debug)]
pub(crate) struct OptInstance {
    pub stream: u32,
    /// Inputs: real objects or placeholders.
    pub inputs: Vec<ObjId>,
    /// Placeholder outputs.
    pub outputs: Vec<ObjId>,
}

/// The optimistic problem.
pub(crate) struct Optimistic {
    pub universe: Universe,
    /// Real facts followed by optimistic ones.
    pub init: Vec<GroundAtom>,
    /// Objects with ids from here on are placeholders.
    pub first_opt: ObjId,
    pub insts: Vec<OptInstance>,
    /// For each optimistic fact, the cheapest instance certifying it and its total effort.
    pub supporter: FxMap<GroundAtom, (u32, f64)>,
    /// Placeholder -> instance creating it.
    pub creator: FxMap<ObjId, u32>,
    /// True when no instance was cut by the level limit or the size limit.
    pub fixpoint: bool,
}

/// Instantiates optimistically up to `level_limit` stream applications deep (tests do not
/// count as a level) and at most `max_insts` instances.
pub(crate) fn instantiate(eng: &mut Engine<'_>, level_limit: u32, max_insts: usize) -> Optimistic {
    let mut universe = eng.universe.clone();
    let first_opt = universe.len() as ObjId;
    let n_preds = eng.p.domain.preds.len();
    let mut store = FactStore::new(n_preds);
    for a in &eng.fact_list {
        store.insert(a.pred, &a.args);
    }
    let mut opt = Optimistic {
        universe: Universe::new(&eng.p.domain.types),
        init: eng.fact_list.clone(),
        first_opt,
        insts: Vec::new(),
        supporter: FxMap::default(),
        creator: FxMap::default(),
        fixpoint: true,
    };
    let mut obj_level: FxMap<ObjId, u32> = FxMap::default();
    let mut seen: FxSet<(u32, Vec<ObjId>)> = FxSet::default();
    let mut old = vec![0u32; n_preds];
    let mut first = true;
    let mut counter = 0u32;
    loop {
        let cur: Vec<u32> = (0..n_preds as PredId)
            .map(|p| store.count(p) as u32)
            .collect();
        let combos = stream_bindings(&eng.p.streams, &store, &universe, &old, &cur, first);
        old = cur;
        first = false;
        let mut any = false;
        for (stream, inputs) in combos {
            if !seen.insert((stream, inputs.clone())) {
                continue;
            }
            let info = &eng.p.streams[stream as usize];
            if !info.optimistic_success {
                continue;
            }
            let in_level = inputs
                .iter()
                .map(|o| obj_level.get(o).copied().unwrap_or(0))
                .max()
                .unwrap_or(0);
            let level = if info.is_test() {
                in_level
            } else {
                in_level + 1
            };
            if level > level_limit {
                opt.fixpoint = false;
                continue;
            }
            let all_real = inputs.iter().all(|&o| o < first_opt);
            if all_real && eng.domain_holds(stream, &inputs) {
                let id = eng.instance_for(stream, &inputs);
                let inst = &eng.instances[id as usize];
                if inst.exhausted || inst.disabled {
                    continue;
                }
            }
            if opt.insts.len() >= max_insts {
                opt.fixpoint = false;
                break;
            }
            let inst_id = opt.insts.len() as u32;
            let mut binding = inputs.clone();
            let mut outputs = Vec::new();
            for k in info.n_inputs..info.var_types.len() {
                counter += 1;
                let var = info.decl.outputs[k - info.n_inputs]
                    .name
                    .trim_start_matches('?');
                let o = universe.add(&format!("@{var}{counter}"), &info.var_types[k]);
                obj_level.insert(o, level);
                opt.creator.insert(o, inst_id);
                binding.push(o);
                outputs.push(o);
            }
            let domain_effort: f64 = info
                .domain
                .iter()
                .map(|a| {
                    opt.supporter
                        .get(&ground_atom(a, &inputs))
                        .map_or(0.0, |s| s.1)
                })
                .sum();
            let effort = eng.effort(stream) + domain_effort;
            for a in &info.certified {
                let g = ground_atom(a, &binding);
                if store.insert(g.pred, &g.args) {
                    opt.init.push(g.clone());
                    opt.supporter.insert(g, (inst_id, effort));
                } else if let Some(s) = opt.supporter.get_mut(&g) {
                    if effort < s.1 {
                        *s = (inst_id, effort);
                    }
                }
            }
            opt.insts.push(OptInstance {
                stream,
                inputs,
                outputs,
            });
            any = true;
        }
        if !any {
            break;
        }
    }
    opt.universe = universe;
    opt
}

/// The optimistic instances a plan of `task` (over the optimistic problem) relies on, in an
/// order compatible with their dependencies.
pub(crate) fn stream_plan(
    eng: &Engine<'_>,
    opt: &Optimistic,
    task: &Task,
    actions: &[u32],
) -> Vec<u32> {
    let mut needed: Vec<GroundAtom> = Vec::new();
    let mut state = task.init.clone();
    let mut next = Vec::new();
    let mut counters = Vec::new();
    let mut support = vec![u32::MAX; task.facts.len()];
    let mut trace = |state: &[u64], facts: &[FactId], needed: &mut Vec<GroundAtom>| {
        if !facts.iter().any(|&f| task.is_derived[f as usize]) {
            return;
        }
        let mut s = state.to_vec();
        support.fill(u32::MAX);
        task.axioms
            .evaluate(&mut s, &mut counters, Some(&mut support));
        let mut stack: Vec<FactId> = facts
            .iter()
            .copied()
            .filter(|&f| task.is_derived[f as usize])
            .collect();
        let mut seen = FxSet::default();
        while let Some(f) = stack.pop() {
            if !seen.insert(f) {
                continue;
            }
            let r = support[f as usize];
            if r == u32::MAX {
                continue;
            }
            let rule = &task.axioms.rules[r as usize];
            needed.extend(
                rule.support
                    .iter()
                    .map(|&i| task.static_atoms[i as usize].clone()),
            );
            stack.extend(
                rule.pos
                    .iter()
                    .copied()
                    .filter(|&p| task.is_derived[p as usize]),
            );
        }
    };
    let mut args_used: Vec<ObjId> = Vec::new();
    for &a in actions {
        let act = &task.actions[a as usize];
        needed.extend(
            act.support
                .iter()
                .map(|&i| task.static_atoms[i as usize].clone()),
        );
        trace(&state, &act.pre_pos, &mut needed);
        for c in &act.cond {
            let fires = c.pos.iter().all(|&f| bitset::get(&state, f))
                && !c.neg.iter().any(|&f| bitset::get(&state, f));
            if fires {
                needed.extend(
                    c.support
                        .iter()
                        .map(|&i| task.static_atoms[i as usize].clone()),
                );
                trace(&state, &c.pos, &mut needed);
            }
        }
        args_used.extend(act.args.iter().copied().filter(|&o| o >= opt.first_opt));
        let mut counters2 = Vec::new();
        task.apply(&state, a as usize, &mut next, &mut counters2);
        std::mem::swap(&mut state, &mut next);
    }
    trace(&state, &task.goal_pos, &mut needed);

    // Back-chain from the needed optimistic facts through their cheapest supporters.
    let mut chosen: Vec<u32> = Vec::new();
    let mut chosen_set: FxSet<u32> = FxSet::default();
    let mut stack: Vec<u32> = Vec::new();
    for f in &needed {
        if let Some(&(i, _)) = opt.supporter.get(f) {
            stack.push(i);
        }
    }
    for o in args_used {
        if let Some(&i) = opt.creator.get(&o) {
            stack.push(i);
        }
    }
    while let Some(i) = stack.pop() {
        if !chosen_set.insert(i) {
            continue;
        }
        chosen.push(i);
        let inst = &opt.insts[i as usize];
        let info = &eng.p.streams[inst.stream as usize];
        for a in &info.domain {
            if let Some(&(j, _)) = opt.supporter.get(&ground_atom(a, &inst.inputs)) {
                stack.push(j);
            }
        }
        for &o in &inst.inputs {
            if let Some(&j) = opt.creator.get(&o) {
                stack.push(j);
            }
        }
    }
    chosen.sort_unstable();
    chosen
}
