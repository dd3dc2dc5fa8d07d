//! The type hierarchy and the object universe (objects with their types).

use crate::error::ModelError;
use crate::fxhash::FxMap;
use crate::pddl::ast::TypeDecl;
use crate::pddl::Pos;

/// Index of a type; `0` is `object`.
pub type TypeId = u32;
/// Index of an object in a [`Universe`].
pub type ObjId = u32;

/// The declared types with their ancestor sets.
#[derive(Clone, Debug)]
pub struct TypeTable {
    names: Vec<String>,
    index: FxMap<String, TypeId>,
    /// `ancestors[t]` holds `t` itself and every type above it.
    ancestors: Vec<Vec<TypeId>>,
}

impl TypeTable {
    /// Builds the hierarchy. Parent types named in `(:types ...)` count as declared (as in most
    /// planners); `object` always exists.
    pub fn build(decls: &[TypeDecl]) -> Result<Self, ModelError> {
        let mut names = vec!["object".to_string()];
        let mut index = FxMap::default();
        index.insert("object".to_string(), 0);
        let mut positions = vec![Pos::default()];
        let mut intern = |name: &str, pos: Pos, names: &mut Vec<String>| -> TypeId {
            if let Some(&id) = index.get(name) {
                return id;
            }
            let id = names.len() as TypeId;
            names.push(name.to_string());
            index.insert(name.to_string(), id);
            positions.push(pos);
            id
        };
        let mut parents: Vec<Vec<TypeId>> = Vec::new();
        let mut declared = FxMap::default();
        for d in decls {
            if d.name == "object" {
                continue;
            }
            if declared.insert(d.name.clone(), d.pos).is_some() {
                return Err(ModelError::Duplicate {
                    what: "type",
                    name: d.name.clone(),
                    pos: d.pos,
                });
            }
            let id = intern(&d.name, d.pos, &mut names);
            let ps: Vec<TypeId> = d
                .parents
                .iter()
                .map(|p| intern(p, d.pos, &mut names))
                .collect();
            if parents.len() < names.len() {
                parents.resize(names.len(), Vec::new());
            }
            parents[id as usize] = ps;
        }
        parents.resize(names.len(), Vec::new());
        for (t, ps) in parents.iter_mut().enumerate() {
            if t != 0 && ps.is_empty() {
                ps.push(0);
            }
        }
        // Ancestors by depth-first search, detecting cycles.
        let n = names.len();
        let mut ancestors = vec![Vec::new(); n];
        for (t, anc) in ancestors.iter_mut().enumerate() {
            let mut stack = vec![t as TypeId];
            let mut seen = vec![false; n];
            while let Some(u) = stack.pop() {
                if seen[u as usize] {
                    continue;
                }
                seen[u as usize] = true;
                anc.push(u);
                for &p in &parents[u as usize] {
                    if p as usize == t {
                        return Err(ModelError::CyclicType {
                            name: names[t].clone(),
                            pos: positions[t],
                        });
                    }
                    stack.push(p);
                }
            }
            anc.sort_unstable();
        }
        Ok(TypeTable {
            names,
            index,
            ancestors,
        })
    }

    /// The id of a type name.
    pub fn get(&self, name: &str) -> Option<TypeId> {
        self.index.get(name).copied()
    }

    /// The name of a type.
    pub fn name(&self, t: TypeId) -> &str {
        &self.names[t as usize]
    }

    /// Number of types.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Always false (`object` exists).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Whether `a` is `b` or below it.
    pub fn is_subtype(&self, a: TypeId, b: TypeId) -> bool {
        self.ancestors[a as usize].binary_search(&b).is_ok()
    }

    /// `t` and all its ancestors.
    pub fn ancestors(&self, t: TypeId) -> &[TypeId] {
        &self.ancestors[t as usize]
    }

    /// Resolves type names, failing on an undeclared one.
    pub fn resolve(&self, names: &[String], pos: Pos) -> Result<Vec<TypeId>, ModelError> {
        names
            .iter()
            .map(|n| {
                self.get(n).ok_or_else(|| ModelError::UndefinedType {
                    name: n.clone(),
                    pos,
                })
            })
            .collect()
    }

    /// Whether some alternative of `a` and some alternative of `b` are related (one is below
    /// the other), i.e. a value could have both types.
    pub fn compatible(&self, a: &[TypeId], b: &[TypeId]) -> bool {
        a.iter().any(|&x| {
            b.iter()
                .any(|&y| self.is_subtype(x, y) || self.is_subtype(y, x))
        })
    }

    /// Formats a type alternative list (`t` or `(either a b)`).
    pub fn describe(&self, ts: &[TypeId]) -> String {
        if ts.len() == 1 {
            self.name(ts[0]).to_string()
        } else {
            let inner: Vec<&str> = ts.iter().map(|&t| self.name(t)).collect();
            format!("(either {})", inner.join(" "))
        }
    }
}

/// The objects of a planning task with their types. It grows when streams produce values.
#[derive(Clone, Debug)]
pub struct Universe {
    names: Vec<String>,
    index: FxMap<String, ObjId>,
    /// The declared type alternatives of each object.
    declared: Vec<Vec<TypeId>>,
    /// `of_type[t]`: the objects whose type is `t` or below it, in creation order.
    of_type: Vec<Vec<ObjId>>,
    /// `member[t][o]`: whether object `o` has type `t`.
    member: Vec<Vec<bool>>,
    ancestors: Vec<Vec<TypeId>>,
}

impl Universe {
    /// An empty universe over the given types.
    pub fn new(types: &TypeTable) -> Self {
        let n = types.len();
        Universe {
            names: Vec::new(),
            index: FxMap::default(),
            declared: Vec::new(),
            of_type: vec![Vec::new(); n],
            member: vec![Vec::new(); n],
            ancestors: (0..n as TypeId)
                .map(|t| types.ancestors(t).to_vec())
                .collect(),
        }
    }

    /// Adds an object (or returns the existing one of that name).
    pub fn add(&mut self, name: &str, types: &[TypeId]) -> ObjId {
        if let Some(&id) = self.index.get(name) {
            return id;
        }
        let id = self.names.len() as ObjId;
        self.names.push(name.to_string());
        self.index.insert(name.to_string(), id);
        self.declared.push(types.to_vec());
        for m in &mut self.member {
            m.push(false);
        }
        for &t in types {
            for &a in &self.ancestors[t as usize] {
                if !self.member[a as usize][id as usize] {
                    self.member[a as usize][id as usize] = true;
                    self.of_type[a as usize].push(id);
                }
            }
        }
        id
    }

    /// Gives an existing object further types: a stream output (typed) that equals the value
    /// of a known object is that object, so it must also have the output's type.
    pub fn add_types(&mut self, o: ObjId, types: &[TypeId]) {
        for &t in types {
            if !self.declared[o as usize].contains(&t) {
                self.declared[o as usize].push(t);
            }
            for &a in &self.ancestors[t as usize] {
                if !self.member[a as usize][o as usize] {
                    self.member[a as usize][o as usize] = true;
                    let list = &mut self.of_type[a as usize];
                    let at = list.partition_point(|&x| x < o);
                    list.insert(at, o);
                }
            }
        }
    }

    /// Looks an object up by name.
    pub fn get(&self, name: &str) -> Option<ObjId> {
        self.index.get(name).copied()
    }

    /// The name of an object.
    pub fn name(&self, o: ObjId) -> &str {
        &self.names[o as usize]
    }

    /// The declared types of an object.
    pub fn declared_types(&self, o: ObjId) -> &[TypeId] {
        &self.declared[o as usize]
    }

    /// Number of objects.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether there are no objects.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// Whether `o` has type `t`.
    #[inline]
    pub fn is_a(&self, o: ObjId, t: TypeId) -> bool {
        self.member[t as usize][o as usize]
    }

    /// Whether `o` has one of the types `ts`.
    #[inline]
    pub fn is_any(&self, o: ObjId, ts: &[TypeId]) -> bool {
        ts.iter().any(|&t| self.is_a(o, t))
    }

    /// The objects of type `t` (including subtypes).
    pub fn of_type(&self, t: TypeId) -> &[ObjId] {
        &self.of_type[t as usize]
    }

    /// The objects having one of the types `ts`, without duplicates, in id order.
    pub fn of_types(&self, ts: &[TypeId]) -> Vec<ObjId> {
        if ts.len() == 1 {
            return self.of_type(ts[0]).to_vec();
        }
        let mut v: Vec<ObjId> = ts
            .iter()
            .flat_map(|&t| self.of_type(t).iter().copied())
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }
}
