//! The fact store used during grounding and the join that enumerates the variable bindings
//! satisfying a conjunction of positive atoms (a small Datalog engine).

use crate::fxhash::FxMap;
use crate::model::{ObjId, PredId, TypeId, Universe};
use crate::normalize::{LAtom, LTerm};

/// Marker for an unbound variable in a binding.
pub const UNBOUND: ObjId = ObjId::MAX;

/// Ground atoms grouped by predicate, in insertion order, with an index for membership.
#[derive(Clone, Debug, Default)]
pub struct FactStore {
    lists: Vec<Vec<Box<[ObjId]>>>,
    index: Vec<FxMap<Box<[ObjId]>, u32>>,
    /// `by_arg[pred][position][object]`: positions (increasing) of the atoms with that
    /// object at that argument position.
    by_arg: Vec<Vec<FxMap<ObjId, Vec<u32>>>>,
}

impl FactStore {
    /// A store for `n_preds` predicates.
    pub fn new(n_preds: usize) -> Self {
        FactStore {
            lists: vec![Vec::new(); n_preds],
            index: vec![FxMap::default(); n_preds],
            by_arg: vec![Vec::new(); n_preds],
        }
    }

    /// Inserts an atom; returns true if it is new.
    pub fn insert(&mut self, pred: PredId, args: &[ObjId]) -> bool {
        let p = pred as usize;
        if self.index[p].contains_key(args) {
            return false;
        }
        let boxed: Box<[ObjId]> = args.into();
        let at = self.lists[p].len() as u32;
        self.index[p].insert(boxed.clone(), at);
        self.lists[p].push(boxed);
        let by_arg = &mut self.by_arg[p];
        if by_arg.len() < args.len() {
            by_arg.resize(args.len(), FxMap::default());
        }
        for (k, &o) in args.iter().enumerate() {
            by_arg[k].entry(o).or_default().push(at);
        }
        true
    }

    /// Positions of the atoms of `pred` with `obj` as argument `k`, in increasing order.
    #[inline]
    pub fn with_arg(&self, pred: PredId, k: usize, obj: ObjId) -> &[u32] {
        self.by_arg[pred as usize]
            .get(k)
            .and_then(|m| m.get(&obj))
            .map_or(&[], Vec::as_slice)
    }

    /// Position of an atom in its predicate's list, if present.
    #[inline]
    pub fn position(&self, pred: PredId, args: &[ObjId]) -> Option<u32> {
        self.index[pred as usize].get(args).copied()
    }

    /// Whether the atom is present.
    #[inline]
    pub fn contains(&self, pred: PredId, args: &[ObjId]) -> bool {
        self.index[pred as usize].contains_key(args)
    }

    /// The atoms of a predicate.
    pub fn of(&self, pred: PredId) -> &[Box<[ObjId]>] {
        &self.lists[pred as usize]
    }

    /// Number of atoms of a predicate.
    pub fn count(&self, pred: PredId) -> usize {
        self.lists[pred as usize].len()
    }

    /// Number of predicates.
    pub fn n_preds(&self) -> usize {
        self.lists.len()
    }
}

/// A join problem: positive atoms to match, variables to bind, and their types.
pub struct JoinSpec<'a> {
    /// Atoms that must be in the store.
    pub atoms: &'a [LAtom],
    /// For each atom, the range of list positions it may match (semi-naive evaluation).
    pub ranges: &'a [(u32, u32)],
    /// Variables that must be bound in the output (others may stay unbound).
    pub bind: &'a [u32],
    /// Types of all variables.
    pub var_types: &'a [Vec<TypeId>],
}

/// Enumerates bindings (as slices indexed by variable, [`UNBOUND`] for unused variables) that
/// satisfy `spec`; `emit` returns false to stop early. `binding` must have one slot per
/// variable and may pre-bind some.
pub fn join(
    store: &FactStore,
    universe: &Universe,
    spec: &JoinSpec<'_>,
    binding: &mut Vec<ObjId>,
    emit: &mut dyn FnMut(&[ObjId]) -> bool,
) -> bool {
    let mut done = vec![false; spec.atoms.len()];
    join_rec(store, universe, spec, binding, &mut done, emit)
}

fn join_rec(
    store: &FactStore,
    universe: &Universe,
    spec: &JoinSpec<'_>,
    binding: &mut Vec<ObjId>,
    done: &mut [bool],
    emit: &mut dyn FnMut(&[ObjId]) -> bool,
) -> bool {
    // Pick the pending atom with the fewest candidate atoms: fully bound atoms are a single
    // lookup; otherwise the shortest argument index among the bound positions.
    // (atom index, candidate count, the bound position and value used as the index key).
    type Choice = (usize, usize, Option<(usize, ObjId)>);
    let mut best: Option<Choice> = None;
    for (i, a) in spec.atoms.iter().enumerate() {
        if done[i] {
            continue;
        }
        let (lo, hi) = spec.ranges[i];
        let mut unbound = 0;
        let mut size = hi.saturating_sub(lo) as usize;
        let mut key = None;
        for (k, t) in a.args.iter().enumerate() {
            let o = match *t {
                LTerm::Var(v) => binding[v as usize],
                LTerm::Obj(o) => o,
            };
            if o == UNBOUND {
                unbound += 1;
                continue;
            }
            let n = store.with_arg(a.pred, k, o).len();
            if n < size {
                size = n;
                key = Some((k, o));
            }
        }
        let cost = if unbound == 0 { 0 } else { size.max(1) };
        if best.as_ref().is_none_or(|b| cost < b.1) {
            best = Some((i, cost, if unbound == 0 { None } else { key }));
        }
    }
    let Some((i, cost, key)) = best else {
        return bind_rest(universe, spec, binding, 0, emit);
    };
    let unbound = usize::from(cost != 0);
    let atom = &spec.atoms[i];
    let (lo, hi) = spec.ranges[i];
    done[i] = true;
    let mut keep_going = true;
    if unbound == 0 {
        let args: smallvec::Args = atom
            .args
            .iter()
            .map(|t| match *t {
                LTerm::Var(v) => binding[v as usize],
                LTerm::Obj(o) => o,
            })
            .collect();
        if let Some(p) = store.position(atom.pred, &args) {
            if p >= lo && p < hi {
                keep_going = join_rec(store, universe, spec, binding, done, emit);
            }
        }
    } else {
        let list = store.of(atom.pred);
        let hi = (hi as usize).min(list.len()) as u32;
        let mut newly: Vec<u32> = Vec::with_capacity(atom.args.len());
        let mut visit = |pos: u32, binding: &mut Vec<ObjId>, done: &mut [bool]| -> bool {
            let tuple = &list[pos as usize];
            newly.clear();
            let mut ok = true;
            for (t, &o) in atom.args.iter().zip(tuple.iter()) {
                match *t {
                    LTerm::Obj(c) => {
                        if c != o {
                            ok = false;
                            break;
                        }
                    }
                    LTerm::Var(v) => {
                        let slot = binding[v as usize];
                        if slot == UNBOUND {
                            if !universe.is_any(o, &spec.var_types[v as usize]) {
                                ok = false;
                                break;
                            }
                            binding[v as usize] = o;
                            newly.push(v);
                        } else if slot != o {
                            ok = false;
                            break;
                        }
                    }
                }
            }
            let mut go = true;
            if ok {
                go = join_rec(store, universe, spec, binding, done, emit);
            }
            for &v in &newly {
                binding[v as usize] = UNBOUND;
            }
            go
        };
        match key {
            Some((k, o)) => {
                let idx = store.with_arg(atom.pred, k, o);
                let a = idx.partition_point(|&p| p < lo);
                let b = idx.partition_point(|&p| p < hi);
                for &pos in &idx[a..b] {
                    if !visit(pos, binding, done) {
                        keep_going = false;
                        break;
                    }
                }
            }
            None => {
                for pos in lo..hi.max(lo) {
                    if !visit(pos, binding, done) {
                        keep_going = false;
                        break;
                    }
                }
            }
        }
    }
    done[i] = false;
    keep_going
}

/// Binds the remaining required variables by enumerating the objects of their types.
fn bind_rest(
    universe: &Universe,
    spec: &JoinSpec<'_>,
    binding: &mut Vec<ObjId>,
    from: usize,
    emit: &mut dyn FnMut(&[ObjId]) -> bool,
) -> bool {
    let mut k = from;
    while k < spec.bind.len() && binding[spec.bind[k] as usize] != UNBOUND {
        k += 1;
    }
    if k == spec.bind.len() {
        return emit(binding);
    }
    let v = spec.bind[k] as usize;
    let candidates = universe.of_types(&spec.var_types[v]);
    for o in candidates {
        binding[v] = o;
        if !bind_rest(universe, spec, binding, k + 1, emit) {
            binding[v] = UNBOUND;
            return false;
        }
    }
    binding[v] = UNBOUND;
    true
}

/// A tiny inline vector for atom arguments, to avoid a heap allocation per membership test.
pub mod smallvec {
    use crate::model::ObjId;
    use std::ops::Deref;

    /// Up to 8 arguments inline; more spill to the heap.
    pub enum Args {
        /// Inline storage.
        Inline([ObjId; 8], usize),
        /// Heap storage.
        Heap(Vec<ObjId>),
    }

    impl FromIterator<ObjId> for Args {
        fn from_iter<I: IntoIterator<Item = ObjId>>(iter: I) -> Self {
            let mut buf = [0; 8];
            let mut n = 0;
            let mut heap: Option<Vec<ObjId>> = None;
            for x in iter {
                if let Some(h) = heap.as_mut() {
                    h.push(x);
                } else if n < 8 {
                    buf[n] = x;
                    n += 1;
                } else {
                    let mut h = buf.to_vec();
                    h.push(x);
                    heap = Some(h);
                }
            }
            match heap {
                Some(h) => Args::Heap(h),
                None => Args::Inline(buf, n),
            }
        }
    }

    impl Deref for Args {
        type Target = [ObjId];
        fn deref(&self) -> &[ObjId] {
            match self {
                Args::Inline(b, n) => &b[..*n],
                Args::Heap(h) => h,
            }
        }
    }
}
