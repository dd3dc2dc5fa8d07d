//! State storage: all states packed in one arena, with an open-addressing hash table for
//! duplicate detection, plus the successor generator.

use crate::bitset;
use crate::fxhash::FxHasher;
use crate::ground::Task;
use std::hash::Hasher;

const EMPTY: u32 = u32::MAX;

/// Every state seen by a search, each stored once.
#[derive(Clone, Debug)]
pub struct StateRegistry {
    words: usize,
    arena: Vec<u64>,
    hashes: Vec<u64>,
    slots: Vec<u32>,
}

fn hash_state(s: &[u64]) -> u64 {
    let mut h = FxHasher::default();
    for &w in s {
        h.write_u64(w);
    }
    h.finish() | 1
}

impl StateRegistry {
    /// An empty registry for states of `words` words.
    pub fn new(words: usize) -> Self {
        StateRegistry {
            words,
            arena: Vec::new(),
            hashes: Vec::new(),
            slots: vec![EMPTY; 1024],
        }
    }

    /// Number of states stored.
    pub fn len(&self) -> usize {
        self.hashes.len()
    }

    /// Whether no state is stored.
    pub fn is_empty(&self) -> bool {
        self.hashes.is_empty()
    }

    /// The state with id `id`.
    #[inline]
    pub fn get(&self, id: u32) -> &[u64] {
        let w = self.words;
        &self.arena[id as usize * w..(id as usize + 1) * w]
    }

    /// Returns `(id, true)` if `s` is new (and stores it), `(id, false)` if already known.
    pub fn insert(&mut self, s: &[u64]) -> (u32, bool) {
        debug_assert_eq!(s.len(), self.words);
        let h = hash_state(s);
        let mask = self.slots.len() - 1;
        let mut i = (h as usize) & mask;
        loop {
            let id = self.slots[i];
            if id == EMPTY {
                break;
            }
            if self.hashes[id as usize] == h && self.get(id) == s {
                return (id, false);
            }
            i = (i + 1) & mask;
        }
        let id = self.hashes.len() as u32;
        self.slots[i] = id;
        self.hashes.push(h);
        self.arena.extend_from_slice(s);
        if self.hashes.len() * 2 > self.slots.len() {
            self.grow();
        }
        (id, true)
    }

    fn grow(&mut self) {
        let cap = self.slots.len() * 2;
        self.slots = vec![EMPTY; cap];
        let mask = cap - 1;
        for (id, &h) in self.hashes.iter().enumerate() {
            let mut i = (h as usize) & mask;
            while self.slots[i] != EMPTY {
                i = (i + 1) & mask;
            }
            self.slots[i] = id as u32;
        }
    }
}

/// Finds the applicable actions of a state by indexing each action under one of its
/// positive preconditions, so only actions whose key fact is true are checked.
#[derive(Clone, Debug)]
pub struct SuccessorGenerator {
    by_fact: Vec<Vec<u32>>,
    unkeyed: Vec<u32>,
}

impl SuccessorGenerator {
    /// Builds the index for `task`.
    pub fn new(task: &Task) -> Self {
        let mut by_fact = vec![Vec::new(); task.facts.len()];
        let mut count = vec![0usize; task.facts.len()];
        for a in &task.actions {
            for &f in &a.pre_pos {
                count[f as usize] += 1;
            }
        }
        let mut unkeyed = Vec::new();
        for (i, a) in task.actions.iter().enumerate() {
            // Key on the rarest precondition fact: fewer false candidates.
            match a.pre_pos.iter().min_by_key(|&&f| count[f as usize]) {
                Some(&f) => by_fact[f as usize].push(i as u32),
                None => unkeyed.push(i as u32),
            }
        }
        SuccessorGenerator { by_fact, unkeyed }
    }

    /// Writes the applicable actions of `state` into `out`, sorted by action index.
    pub fn applicable(&self, task: &Task, state: &[u64], out: &mut Vec<u32>) {
        out.clear();
        for f in bitset::ones(state) {
            if let Some(list) = self.by_fact.get(f as usize) {
                for &a in list {
                    if task.applicable(state, a as usize) {
                        out.push(a);
                    }
                }
            }
        }
        for &a in &self.unkeyed {
            if task.applicable(state, a as usize) {
                out.push(a);
            }
        }
        out.sort_unstable();
    }
}
