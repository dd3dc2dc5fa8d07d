//! The checked model: a domain and problem whose names are resolved to ids, with typing and
//! scope checked. Everything after parsing works on these tables.

mod check;
pub mod types;

pub use check::{
    check_domain, check_problem, DomainModel, FuncInfo, FuncKind, PredInfo, PredKind, ProblemModel,
};
pub use types::{ObjId, TypeId, TypeTable, Universe};

/// Index of a predicate in [`DomainModel::preds`].
pub type PredId = u32;
/// Index of a function in [`DomainModel::funcs`].
pub type FuncId = u32;

/// A ground atom: a predicate applied to objects.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct GroundAtom {
    /// The predicate.
    pub pred: PredId,
    /// The arguments.
    pub args: Box<[ObjId]>,
}

impl GroundAtom {
    /// Builds an atom.
    pub fn new(pred: PredId, args: impl Into<Box<[ObjId]>>) -> Self {
        GroundAtom {
            pred,
            args: args.into(),
        }
    }

    /// Formats the atom as `(pred a b)`.
    pub fn display(&self, domain: &DomainModel, universe: &Universe) -> String {
        let mut s = format!("({}", domain.preds[self.pred as usize].name);
        for &a in self.args.iter() {
            s.push(' ');
            s.push_str(universe.name(a));
        }
        s.push(')');
        s
    }
}
