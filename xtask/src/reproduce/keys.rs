//! Differences between two JSON keys, for the error a checkpoint or job file gets when it was
//! written for other settings: the ch. 6 job fingerprints and set-up entries and the ch. 8 job
//! store all name the differing fields, and the values on both sides, the same way. Also the
//! digest that names a design inside a key without copying it ([`hash_f64s`]).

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

/// FNV-1a (64 bit) of the bits of `values`, as 16 hex digits: names a design in a key without
/// copying it (a changed value changes the hash except with probability ≈ 2⁻⁶⁴).
pub fn hash_f64s(values: impl IntoIterator<Item = f64>) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in values {
        for b in v.to_bits().to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    format!("{h:016x}")
}

#[cfg(test)]
mod tests {
    use super::hash_f64s;

    /// The design hash changes with any one bit of any value, and not with nothing.
    #[test]
    fn the_design_hash_sees_every_bit() {
        let v = [1.0, -2.5, 3e-8];
        let h = hash_f64s(v);
        assert_eq!(h, hash_f64s(v.to_vec()));
        for i in 0..v.len() {
            for bit in [0, 17, 52, 63] {
                let mut w = v;
                w[i] = f64::from_bits(w[i].to_bits() ^ (1 << bit));
                assert_ne!(hash_f64s(w), h, "value {i} bit {bit}");
            }
        }
        assert_ne!(hash_f64s(v[..2].iter().copied()), h);
    }
}
