//! Error types. Every error names the offending value and, for source-level problems, the
//! line and column where it appears.

use crate::pddl::Pos;

/// A syntax error in a PDDL domain, problem or stream file.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{pos}: {message}")]
pub struct ParseError {
    /// Where the problem was found.
    pub pos: Pos,
    /// What is wrong.
    pub message: String,
}

impl ParseError {
    /// Builds an error at `pos`.
    pub fn new(pos: Pos, message: impl Into<String>) -> Self {
        ParseError {
            pos,
            message: message.into(),
        }
    }
}

/// A semantic error: the files parse but do not make a well-formed planning task.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// A type is used but never declared.
    #[error("{pos}: undefined type '{name}'")]
    UndefinedType {
        /// The type name.
        name: String,
        /// Where it is used.
        pos: Pos,
    },
    /// A predicate is used but never declared.
    #[error("{pos}: undefined predicate '{name}'")]
    UndefinedPredicate {
        /// The predicate name.
        name: String,
        /// Where it is used.
        pos: Pos,
    },
    /// A function is used but never declared.
    #[error("{pos}: undefined function '{name}'")]
    UndefinedFunction {
        /// The function name.
        name: String,
        /// Where it is used.
        pos: Pos,
    },
    /// An object or constant is used but never declared.
    #[error("{pos}: undefined object '{name}'")]
    UndefinedObject {
        /// The object name.
        name: String,
        /// Where it is used.
        pos: Pos,
    },
    /// A variable is used outside the scope that binds it.
    #[error("{pos}: variable '{name}' is not bound here")]
    UnboundVariable {
        /// The variable name.
        name: String,
        /// Where it is used.
        pos: Pos,
    },
    /// A predicate or function is applied to the wrong number of arguments.
    #[error("{pos}: '{name}' takes {expected} argument(s) but is given {got}")]
    ArityMismatch {
        /// Predicate or function name.
        name: String,
        /// Declared arity.
        expected: usize,
        /// Arity used.
        got: usize,
        /// Where it is used.
        pos: Pos,
    },
    /// An argument's type does not fit the parameter's type.
    #[error("{pos}: argument '{arg}' of '{name}' has type {got}, expected {expected}")]
    TypeMismatch {
        /// Predicate, function or action name.
        name: String,
        /// The argument.
        arg: String,
        /// Type required.
        expected: String,
        /// Type found.
        got: String,
        /// Where it is used.
        pos: Pos,
    },
    /// A name is defined twice.
    #[error("{pos}: {what} '{name}' is defined more than once")]
    Duplicate {
        /// What kind of thing (type, predicate, action, object, ...).
        what: &'static str,
        /// The name.
        name: String,
        /// Where the second definition is.
        pos: Pos,
    },
    /// A requirement or construct this planner does not support.
    #[error("{pos}: unsupported: {what}")]
    Unsupported {
        /// What is not supported.
        what: String,
        /// Where it appears.
        pos: Pos,
    },
    /// The problem names a different domain.
    #[error("{pos}: problem is for domain '{got}' but the domain is '{expected}'")]
    DomainMismatch {
        /// Name of the loaded domain.
        expected: String,
        /// Name in the problem.
        got: String,
        /// Where the problem names it.
        pos: Pos,
    },
    /// A derived predicate appears in an effect or the initial state.
    #[error("{pos}: derived predicate '{name}' may not be {place}")]
    DerivedMisused {
        /// The predicate.
        name: String,
        /// "set by an effect" or "listed in :init".
        place: &'static str,
        /// Where.
        pos: Pos,
    },
    /// The type hierarchy contains a cycle.
    #[error("{pos}: type '{name}' is its own ancestor")]
    CyclicType {
        /// A type on the cycle.
        name: String,
        /// Where it is declared.
        pos: Pos,
    },
    /// Derived predicates depend on their own negation.
    #[error("derived predicates are not stratifiable: '{name}' depends negatively on itself")]
    NotStratifiable {
        /// A predicate on the negative cycle.
        name: String,
    },
    /// A stream certifies a predicate that nothing reads.
    #[error("{pos}: stream '{stream}' certifies '{predicate}', which no action, axiom, goal or stream domain uses")]
    UnusedCertified {
        /// The stream.
        stream: String,
        /// The predicate.
        predicate: String,
        /// Where the stream is declared.
        pos: Pos,
    },
    /// A stream certifies a predicate that actions change.
    #[error("{pos}: stream '{stream}' certifies '{predicate}', which an action effect changes (streams may only certify static facts)")]
    CertifiedFluent {
        /// The stream.
        stream: String,
        /// The predicate.
        predicate: String,
        /// Where the stream is declared.
        pos: Pos,
    },
    /// Compiling disjunctions or quantifiers would create too many clauses or copies.
    #[error("{pos}: compiling away disjunctions/quantifiers of '{name}' needs more than {limit} clauses")]
    TooLarge {
        /// The action, axiom or "goal".
        name: String,
        /// The limit that was hit.
        limit: usize,
        /// Where it is defined.
        pos: Pos,
    },
    /// A bad numeric value (negative cost, non-finite number).
    #[error("{pos}: invalid number '{value}': {why}")]
    BadNumber {
        /// The value as text.
        value: String,
        /// Why it is rejected.
        why: &'static str,
        /// Where it appears.
        pos: Pos,
    },
}

/// A failure of a user-supplied stream or cost function.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StreamError {
    /// A declared stream or function has no Rust implementation registered.
    #[error("stream or function '{name}' is declared but no implementation is registered")]
    NotRegistered {
        /// The declared name.
        name: String,
    },
    /// An implementation is registered under a name that no declaration has.
    #[error(
        "an implementation is registered for '{name}', which the stream file does not declare"
    )]
    NotDeclared {
        /// The registered name.
        name: String,
    },
    /// The stream panicked.
    #[error("stream '{stream}' panicked on inputs ({inputs}): {message}")]
    Panicked {
        /// The stream.
        stream: String,
        /// The inputs, formatted.
        inputs: String,
        /// The panic message.
        message: String,
    },
    /// The stream yielded a tuple of the wrong length.
    #[error(
        "stream '{stream}' yielded a tuple of {got} value(s) but declares {expected} output(s)"
    )]
    WrongArity {
        /// The stream.
        stream: String,
        /// Declared number of outputs.
        expected: usize,
        /// Length of the yielded tuple.
        got: usize,
    },
    /// The stream yielded a non-finite number.
    #[error("stream '{stream}' yielded a non-finite number in output {output}: {value:?}")]
    NonFinite {
        /// The stream.
        stream: String,
        /// Index of the output.
        output: usize,
        /// The offending vector.
        value: Vec<f64>,
    },
    /// A cost function returned a negative or non-finite cost.
    #[error(
        "cost function '{function}' returned {value} on ({inputs}); costs must be finite and >= 0"
    )]
    BadCost {
        /// The function.
        function: String,
        /// The inputs, formatted.
        inputs: String,
        /// The returned value.
        value: f64,
    },
}

/// Any error of this crate.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Error {
    /// Syntax error.
    #[error("parse error: {0}")]
    Parse(#[from] ParseError),
    /// Semantic error.
    #[error("model error: {0}")]
    Model(#[from] ModelError),
    /// Stream implementation error.
    #[error("stream error: {0}")]
    Stream(#[from] StreamError),
    /// Grounding or instantiation exceeded a size limit.
    #[error("{what} exceeds the limit of {limit}")]
    Limit {
        /// What grew too large.
        what: &'static str,
        /// The limit.
        limit: usize,
    },
    /// An option has an invalid value.
    #[error("invalid option {name} = {value}: {why}")]
    BadOption {
        /// Option name.
        name: &'static str,
        /// Its value, formatted.
        value: String,
        /// Why it is rejected.
        why: &'static str,
    },
}
