//! Derived predicates: stratification and the per-state evaluation of ground axioms
//! (stratified negation as failure, as in PDDL 2.2).

use super::{FactId, GroundRule};
use crate::bitset;
use crate::error::ModelError;
use crate::model::{DomainModel, PredId, PredKind};
use crate::normalize::Rule;

/// Computes a stratum for every derived predicate: a rule's head is at least as high as each
/// positive derived body predicate and strictly higher than each negated one.
pub fn stratify(dm: &DomainModel, rules: &[Rule], n_preds: usize) -> Result<Vec<u32>, ModelError> {
    let mut stratum = vec![0u32; n_preds];
    let is_derived = |p: PredId| {
        (p as usize) >= dm.preds.len() || dm.preds[p as usize].kind == PredKind::Derived
    };
    let n_derived = (0..n_preds as PredId).filter(|&p| is_derived(p)).count() as u32;
    loop {
        let mut changed = false;
        for r in rules {
            let h = r.head.pred as usize;
            for l in &r.body.lits {
                let q = l.atom.pred;
                if !is_derived(q) {
                    continue;
                }
                let need = stratum[q as usize] + u32::from(!l.positive);
                if stratum[h] < need {
                    stratum[h] = need;
                    changed = true;
                    if need > n_derived {
                        let name = dm
                            .preds
                            .get(h)
                            .map(|p| p.name.clone())
                            .unwrap_or_else(|| "goal".to_string());
                        return Err(ModelError::NotStratifiable { name });
                    }
                }
            }
        }
        if !changed {
            return Ok(stratum);
        }
    }
}

/// Evaluates ground axioms in a state.
#[derive(Clone, Debug, Default)]
pub struct AxiomEvaluator {
    /// Rules sorted by stratum.
    pub rules: Vec<GroundRule>,
    /// `strata[s]` is the range of `rules` in stratum `s`.
    strata: Vec<(u32, u32)>,
    /// Rules (indices) having a fact in their positive body.
    triggers: Vec<Vec<u32>>,
    /// Every derived fact.
    derived: Vec<FactId>,
    /// Stratum of each rule.
    rule_stratum: Vec<u32>,
}

impl AxiomEvaluator {
    /// Builds the evaluator; `rules` carry their stratum.
    pub fn new(mut rules: Vec<(u32, GroundRule)>, derived: Vec<FactId>, n_facts: usize) -> Self {
        rules.sort_by_key(|(s, _)| *s);
        let mut strata = Vec::new();
        let mut start = 0usize;
        for i in 0..=rules.len() {
            if i == rules.len() || rules[i].0 != rules[start].0 {
                if i > start {
                    strata.push((start as u32, i as u32));
                }
                start = i;
            }
        }
        let mut triggers = vec![Vec::new(); n_facts];
        for (i, (_, r)) in rules.iter().enumerate() {
            for &f in &r.pos {
                triggers[f as usize].push(i as u32);
            }
        }
        let rule_stratum = rules.iter().map(|(s, _)| *s).collect();
        AxiomEvaluator {
            rules: rules.into_iter().map(|(_, r)| r).collect(),
            strata,
            triggers,
            derived,
            rule_stratum,
        }
    }

    /// Whether there are any axioms.
    pub fn is_empty(&self) -> bool {
        self.rules.is_empty()
    }

    /// Recomputes all derived facts of `state` from its base facts. `counters` is scratch
    /// space; when `support` is given, it receives for each derived fact the rule deriving it.
    pub fn evaluate(
        &self,
        state: &mut [u64],
        counters: &mut Vec<u32>,
        mut support: Option<&mut Vec<u32>>,
    ) {
        if self.rules.is_empty() {
            return;
        }
        for &f in &self.derived {
            bitset::clear(state, f);
        }
        counters.clear();
        counters.resize(self.rules.len(), 0);
        let mut queue: Vec<FactId> = Vec::new();
        for &(lo, hi) in &self.strata {
            let s = self.rule_stratum[lo as usize];
            for r in lo..hi {
                let rule = &self.rules[r as usize];
                if rule.neg.iter().any(|&f| bitset::get(state, f)) {
                    counters[r as usize] = u32::MAX;
                    continue;
                }
                counters[r as usize] =
                    rule.pos.iter().filter(|&&f| !bitset::get(state, f)).count() as u32;
            }
            for r in lo..hi {
                if counters[r as usize] == 0 {
                    let h = self.rules[r as usize].head;
                    if !bitset::get(state, h) {
                        bitset::set(state, h);
                        if let Some(sup) = support.as_deref_mut() {
                            sup[h as usize] = r;
                        }
                        queue.push(h);
                    }
                }
            }
            while let Some(f) = queue.pop() {
                for &r in &self.triggers[f as usize] {
                    if self.rule_stratum[r as usize] != s {
                        continue;
                    }
                    let c = &mut counters[r as usize];
                    if *c == u32::MAX || *c == 0 {
                        continue;
                    }
                    *c -= 1;
                    if *c == 0 {
                        let h = self.rules[r as usize].head;
                        if !bitset::get(state, h) {
                            bitset::set(state, h);
                            if let Some(sup) = support.as_deref_mut() {
                                sup[h as usize] = r;
                            }
                            queue.push(h);
                        }
                    }
                }
            }
        }
    }
}
