//! Values bound to objects: symbols, real vectors (poses, grasps, configurations) or opaque
//! data (trajectories, meshes) that only the user's streams understand.

use std::any::Any;
use std::fmt;
use std::sync::Arc;

/// The value of an object.
#[derive(Clone)]
pub enum Value {
    /// A symbol: a PDDL object without a continuous value.
    Obj(Arc<str>),
    /// A real vector.
    Real(Vec<f64>),
    /// Anything else; compared by identity.
    Opaque(Arc<dyn Any + Send + Sync>),
}

impl Value {
    /// A symbol value.
    pub fn sym(name: &str) -> Self {
        Value::Obj(name.into())
    }

    /// A real vector value.
    pub fn real(v: impl Into<Vec<f64>>) -> Self {
        Value::Real(v.into())
    }

    /// An opaque value.
    pub fn opaque<T: Any + Send + Sync>(v: T) -> Self {
        Value::Opaque(Arc::new(v))
    }

    /// The vector, if this is a real value.
    pub fn as_real(&self) -> Option<&[f64]> {
        match self {
            Value::Real(v) => Some(v),
            _ => None,
        }
    }

    /// The symbol, if this is one.
    pub fn as_sym(&self) -> Option<&str> {
        match self {
            Value::Obj(s) => Some(s),
            _ => None,
        }
    }

    /// The opaque payload as `T`, if it is one.
    pub fn downcast<T: Any>(&self) -> Option<&T> {
        match self {
            Value::Opaque(a) => a.downcast_ref::<T>(),
            _ => None,
        }
    }

    /// A key for deduplication: equal keys mean the same object.
    pub(crate) fn key(&self) -> ValueKey {
        match self {
            Value::Obj(s) => ValueKey::Obj(s.clone()),
            // -0.0 and 0.0 are the same pose.
            Value::Real(v) => ValueKey::Real(
                v.iter()
                    .map(|x| if *x == 0.0 { 0 } else { x.to_bits() })
                    .collect(),
            ),
            Value::Opaque(a) => ValueKey::Opaque(Arc::as_ptr(a) as *const () as usize),
        }
    }
}

impl PartialEq for Value {
    fn eq(&self, o: &Self) -> bool {
        self.key() == o.key()
    }
}

impl fmt::Debug for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Value::Obj(s) => write!(f, "{s}"),
            Value::Real(v) => write!(f, "{v:?}"),
            Value::Opaque(a) => write!(f, "<opaque {:p}>", Arc::as_ptr(a)),
        }
    }
}

/// Hashable identity of a value.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub(crate) enum ValueKey {
    Obj(Arc<str>),
    Real(Vec<u64>),
    Opaque(usize),
}

/// Formats values as `a, [1.0, 2.0], ...` for error messages.
pub(crate) fn format_values(vs: &[Value]) -> String {
    vs.iter()
        .map(|v| format!("{v:?}"))
        .collect::<Vec<_>>()
        .join(", ")
}
