//! The PDDL abstract syntax tree: what the parser produces and the checker, the normaliser and
//! the plan validator consume. Names are lower-case; variables keep their leading `?`.

use super::sexpr::Pos;

/// A name with an optional type, as in `?x - block` or `a b - (either t1 t2)`.
#[derive(Clone, Debug, PartialEq)]
pub struct TypedName {
    /// The name (`?x` for variables, `a` for objects).
    pub name: String,
    /// The alternatives of its type (one entry unless `either` was used); `["object"]` if untyped.
    pub types: Vec<String>,
    /// Where the name appears.
    pub pos: Pos,
}

/// An argument of an atom: a variable or an object/constant name.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Term {
    /// A variable, including its leading `?`.
    Var(String),
    /// An object or constant name.
    Const(String),
}

impl Term {
    /// The term's text (variables keep their `?`).
    pub fn name(&self) -> &str {
        match self {
            Term::Var(s) | Term::Const(s) => s,
        }
    }
}

/// A predicate applied to terms: `(on ?x b)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Atom {
    /// Predicate name.
    pub pred: String,
    /// Arguments.
    pub args: Vec<Term>,
    /// Position of the atom's opening parenthesis.
    pub pos: Pos,
}

/// A goal description (precondition, goal, axiom body or effect condition).
#[derive(Clone, Debug, PartialEq, Default)]
pub enum Formula {
    /// The empty precondition.
    #[default]
    True,
    /// A predicate atom.
    Atom(Atom),
    /// `(= a b)`.
    Eq(Term, Term, Pos),
    /// `(not f)`.
    Not(Box<Formula>),
    /// `(and f...)`.
    And(Vec<Formula>),
    /// `(or f...)`.
    Or(Vec<Formula>),
    /// `(imply a b)`.
    Imply(Box<Formula>, Box<Formula>),
    /// `(exists (vars) f)`.
    Exists(Vec<TypedName>, Box<Formula>),
    /// `(forall (vars) f)`.
    Forall(Vec<TypedName>, Box<Formula>),
}

/// A numeric expression allowed as the amount of `(increase (total-cost) ...)`.
#[derive(Clone, Debug, PartialEq)]
pub enum NumExpr {
    /// A non-negative constant.
    Const(f64),
    /// A function term: static (from `:init`) or a stream-declared cost function.
    Func(FuncTerm),
}

/// A function applied to terms: `(distance ?a ?b)`.
#[derive(Clone, Debug, PartialEq)]
pub struct FuncTerm {
    /// Function name.
    pub name: String,
    /// Arguments.
    pub args: Vec<Term>,
    /// Position of the opening parenthesis.
    pub pos: Pos,
}

/// An action effect.
#[derive(Clone, Debug, PartialEq)]
pub enum Effect {
    /// Make an atom true.
    Add(Atom),
    /// Make an atom false.
    Del(Atom),
    /// Several effects.
    And(Vec<Effect>),
    /// `(when condition effect)`.
    When(Formula, Box<Effect>),
    /// `(forall (vars) effect)`.
    Forall(Vec<TypedName>, Box<Effect>),
    /// `(increase (total-cost) amount)`.
    IncreaseCost(NumExpr, Pos),
}

/// `(:types a b - parent)`: a type and its parent types.
#[derive(Clone, Debug, PartialEq)]
pub struct TypeDecl {
    /// Type name.
    pub name: String,
    /// Parent types (usually one; `object` when none is given).
    pub parents: Vec<String>,
    /// Where it is declared.
    pub pos: Pos,
}

/// A predicate or function signature.
#[derive(Clone, Debug, PartialEq)]
pub struct Signature {
    /// Name.
    pub name: String,
    /// Typed parameters.
    pub params: Vec<TypedName>,
    /// Where it is declared.
    pub pos: Pos,
}

/// `(:action ...)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Action {
    /// Action name.
    pub name: String,
    /// Typed parameters.
    pub params: Vec<TypedName>,
    /// Precondition (`Formula::True` if absent).
    pub precondition: Formula,
    /// Effect.
    pub effect: Effect,
    /// Where the action is defined.
    pub pos: Pos,
}

/// `(:derived (head ?x - t) body)`: a derived predicate rule (axiom).
#[derive(Clone, Debug, PartialEq)]
pub struct Axiom {
    /// The derived predicate and its typed parameters.
    pub head: Signature,
    /// The body; free variables other than the head's are existential.
    pub body: Formula,
    /// Where the rule is defined.
    pub pos: Pos,
}

/// A parsed domain file.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Domain {
    /// Domain name.
    pub name: String,
    /// Requirement flags, such as `:strips`, with their positions.
    pub requirements: Vec<(String, Pos)>,
    /// Declared types.
    pub types: Vec<TypeDecl>,
    /// Domain constants.
    pub constants: Vec<TypedName>,
    /// Declared predicates.
    pub predicates: Vec<Signature>,
    /// Declared functions (`total-cost` and static cost functions).
    pub functions: Vec<Signature>,
    /// Actions.
    pub actions: Vec<Action>,
    /// Derived-predicate rules.
    pub axioms: Vec<Axiom>,
}

/// One fact of `:init`.
#[derive(Clone, Debug, PartialEq)]
pub enum InitItem {
    /// A true ground atom.
    Atom(Atom),
    /// `(= (f a b) value)`.
    FuncValue(FuncTerm, f64),
}

/// `(:metric minimize (total-cost))`.
#[derive(Clone, Debug, PartialEq)]
pub struct Metric {
    /// Where the metric is stated.
    pub pos: Pos,
}

/// A parsed problem file.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Problem {
    /// Problem name.
    pub name: String,
    /// Name of the domain it refers to, with its position.
    pub domain: (String, Pos),
    /// Objects.
    pub objects: Vec<TypedName>,
    /// Initial facts and function values.
    pub init: Vec<InitItem>,
    /// Goal.
    pub goal: Formula,
    /// The metric, if any (then action costs count; otherwise plan length).
    pub metric: Option<Metric>,
}

/// `(:stream name :inputs (...) :domain (...) :outputs (...) :certified (...))`.
#[derive(Clone, Debug, PartialEq)]
pub struct StreamDecl {
    /// Stream name; the Rust implementation is registered under it.
    pub name: String,
    /// Input parameters.
    pub inputs: Vec<TypedName>,
    /// Atoms over the inputs that must hold before the stream may be called.
    pub domain: Vec<Atom>,
    /// New values it produces (empty for a test).
    pub outputs: Vec<TypedName>,
    /// Atoms over inputs and outputs that hold for every tuple it yields.
    pub certified: Vec<Atom>,
    /// Where it is declared.
    pub pos: Pos,
}

impl StreamDecl {
    /// A test: a stream with no outputs.
    pub fn is_test(&self) -> bool {
        self.outputs.is_empty()
    }
}

/// `(:function (name ?a ?b) domain)`: a cost term computed in Rust.
#[derive(Clone, Debug, PartialEq)]
pub struct StreamFunctionDecl {
    /// Function name and parameters.
    pub head: Signature,
    /// Atoms the arguments must satisfy.
    pub domain: Vec<Atom>,
    /// Where it is declared.
    pub pos: Pos,
}

/// A parsed `stream.pddl` file.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct StreamFile {
    /// Name after `(define (stream name)`.
    pub name: String,
    /// Streams and tests (`:predicate` declarations become tests).
    pub streams: Vec<StreamDecl>,
    /// Cost functions.
    pub functions: Vec<StreamFunctionDecl>,
}
