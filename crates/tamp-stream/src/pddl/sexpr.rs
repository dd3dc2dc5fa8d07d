//! Lexer and s-expression reader for PDDL text, with line/column positions.
//!
//! PDDL is case-insensitive: every symbol is lower-cased here so that later stages compare
//! names directly. A `;` starts a comment that runs to the end of the line.

use crate::error::ParseError;
use std::fmt;

/// A 1-based line/column position in a source text.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Pos {
    /// Line number, starting at 1.
    pub line: u32,
    /// Column number (in characters), starting at 1.
    pub col: u32,
}

impl fmt::Display for Pos {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}, column {}", self.line, self.col)
    }
}

/// One node of an s-expression tree.
#[derive(Clone, Debug, PartialEq)]
pub enum SExpr {
    /// A symbol, variable (`?x`), keyword (`:action`) or number, lower-cased.
    Atom {
        /// The token text.
        text: String,
        /// Where the token starts.
        pos: Pos,
    },
    /// A parenthesised list.
    List {
        /// The list items.
        items: Vec<SExpr>,
        /// Position of the opening parenthesis.
        pos: Pos,
    },
}

impl SExpr {
    /// Position of the node (opening parenthesis for lists).
    pub fn pos(&self) -> Pos {
        match self {
            SExpr::Atom { pos, .. } | SExpr::List { pos, .. } => *pos,
        }
    }

    /// The symbol text if this node is an atom.
    pub fn as_atom(&self) -> Option<&str> {
        match self {
            SExpr::Atom { text, .. } => Some(text),
            SExpr::List { .. } => None,
        }
    }

    /// The items if this node is a list.
    pub fn as_list(&self) -> Option<&[SExpr]> {
        match self {
            SExpr::List { items, .. } => Some(items),
            SExpr::Atom { .. } => None,
        }
    }

    /// A short description used in error messages (`'foo'` or `a list`).
    pub fn describe(&self) -> String {
        match self {
            SExpr::Atom { text, .. } => format!("'{text}'"),
            SExpr::List { items, .. } => match items.first().and_then(SExpr::as_atom) {
                Some(head) => format!("a list starting with '{head}'"),
                None => "a list".to_string(),
            },
        }
    }
}

/// Reads every top-level s-expression of `src`.
pub fn read_all(src: &str) -> Result<Vec<SExpr>, ParseError> {
    let mut stack: Vec<(Pos, Vec<SExpr>)> = Vec::new();
    let mut top = Vec::new();
    let mut line = 1u32;
    let mut col = 0u32;
    let mut chars = src.chars().peekable();
    let mut token = String::new();
    let mut token_pos = Pos::default();

    // Pushes a finished token (if any) into the innermost open list or the top level.
    fn flush(token: &mut String, pos: Pos, stack: &mut [(Pos, Vec<SExpr>)], top: &mut Vec<SExpr>) {
        if token.is_empty() {
            return;
        }
        let atom = SExpr::Atom {
            text: std::mem::take(token),
            pos,
        };
        match stack.last_mut() {
            Some((_, items)) => items.push(atom),
            None => top.push(atom),
        }
    }

    while let Some(c) = chars.next() {
        if c == '\n' {
            flush(&mut token, token_pos, &mut stack, &mut top);
            line += 1;
            col = 0;
            continue;
        }
        col += 1;
        let here = Pos { line, col };
        match c {
            ';' => {
                flush(&mut token, token_pos, &mut stack, &mut top);
                while let Some(&next) = chars.peek() {
                    if next == '\n' {
                        break;
                    }
                    chars.next();
                }
            }
            '(' => {
                flush(&mut token, token_pos, &mut stack, &mut top);
                stack.push((here, Vec::new()));
            }
            ')' => {
                flush(&mut token, token_pos, &mut stack, &mut top);
                let Some((pos, items)) = stack.pop() else {
                    return Err(ParseError::new(here, "unexpected ')' with no matching '('"));
                };
                let list = SExpr::List { items, pos };
                match stack.last_mut() {
                    Some((_, outer)) => outer.push(list),
                    None => top.push(list),
                }
            }
            c if c.is_whitespace() => flush(&mut token, token_pos, &mut stack, &mut top),
            c => {
                if token.is_empty() {
                    token_pos = here;
                }
                token.extend(c.to_lowercase());
            }
        }
    }
    flush(&mut token, token_pos, &mut stack, &mut top);
    if let Some((pos, _)) = stack.last() {
        return Err(ParseError::new(
            *pos,
            format!("'(' is never closed (the text ends at line {line})"),
        ));
    }
    Ok(top)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positions_and_case() {
        let e = read_all("; comment\n(Define (A ?x)\n  :Foo)").unwrap();
        assert_eq!(e.len(), 1);
        let items = e[0].as_list().unwrap();
        assert_eq!(e[0].pos(), Pos { line: 2, col: 1 });
        assert_eq!(items[0].as_atom(), Some("define"));
        assert_eq!(items[2].as_atom(), Some(":foo"));
        assert_eq!(items[2].pos(), Pos { line: 3, col: 3 });
    }

    #[test]
    fn unbalanced() {
        let err = read_all("(a (b)\n").unwrap_err();
        assert_eq!(err.pos, Pos { line: 1, col: 1 });
        let err = read_all("(a))").unwrap_err();
        assert_eq!(err.pos, Pos { line: 1, col: 4 });
        assert!(err.to_string().contains("line 1, column 4"));
    }
}
