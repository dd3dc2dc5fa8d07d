//! Differences between two JSON keys, for the error a checkpoint or job file gets when it was
//! written for other settings: the ch. 6 job fingerprints and set-up entries and the ch. 8 job
//! store all name the differing fields, and the values on both sides, the same way.

use serde_json::Value;

/// The paths (`a.b`, `a.c[2].d`) where `found` differs from `expected`, at most `cap` of them,
/// appended to `out`: the top-level fields named in `first` come first, in that order, then
/// the others in key order; an array whose elements hold no objects or arrays (a vector of
/// numbers, say) is named as a whole, as is a value of another type.
pub fn diff_paths(
    expected: &Value,
    found: &Value,
    first: &[&str],
    out: &mut Vec<String>,
    cap: usize,
) {
    diff_at(expected, found, first, "", out, cap);
}

fn diff_at(
    expected: &Value,
    found: &Value,
    first: &[&str],
    path: &str,
    out: &mut Vec<String>,
    cap: usize,
) {
    if out.len() >= cap || expected == found {
        return;
    }
    let at = |k: &str| {
        if path.is_empty() {
            k.to_string()
        } else {
            format!("{path}.{k}")
        }
    };
    match (expected, found) {
        (Value::Object(a), Value::Object(b)) => {
            let mut keys: Vec<&String> = Vec::new();
            if path.is_empty() {
                keys.extend(first.iter().filter_map(|f| a.keys().find(|k| k == f)));
            }
            keys.extend(a.keys().filter(|k| !keys.contains(k)).collect::<Vec<_>>());
            for k in keys {
                match b.get(k) {
                    Some(w) => diff_at(&a[k], w, first, &at(k), out, cap),
                    None if out.len() < cap => out.push(at(k)),
                    None => {}
                }
            }
            for k in b.keys().filter(|k| !a.contains_key(*k)) {
                if out.len() < cap {
                    out.push(at(k));
                }
            }
        }
        (Value::Array(a), Value::Array(b))
            if a.len() == b.len() && a.iter().any(|v| v.is_object() || v.is_array()) =>
        {
            for (i, (v, w)) in a.iter().zip(b).enumerate() {
                diff_at(v, w, first, &format!("{path}[{i}]"), out, cap);
            }
        }
        _ => out.push(if path.is_empty() {
            "(the whole key)".into()
        } else {
            path.to_string()
        }),
    }
}

/// The value at a path of [`diff_paths`] (`a.b[2]`), for the error message.
pub fn value_at<'a>(v: &'a Value, path: &str) -> Option<&'a Value> {
    let mut cur = v;
    for part in path.split('.') {
        let (key, idx) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if !key.is_empty() && !key.starts_with('(') {
            cur = cur.get(key)?;
        }
        for i in idx
            .split(['[', ']'])
            .filter(|s| !s.is_empty())
            .map(|s| s.parse::<usize>().ok())
        {
            cur = cur.get(i?)?;
        }
    }
    Some(cur)
}

/// A JSON value shortened to at most 80 characters for an error message (`"absent"` for none).
pub fn short(v: Option<&Value>) -> String {
    match v {
        None => "absent".into(),
        Some(v) => {
            let s = v.to_string();
            if s.chars().count() > 80 {
                format!("{}…", s.chars().take(80).collect::<String>())
            } else {
                s
            }
        }
    }
}
