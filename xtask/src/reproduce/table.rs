//! Plumbing every chapter's reports share: a thread-safe JSONL log, mean/SD/median, and
//! markdown and CSV tables.

use anyhow::Context;
use std::io::Write;
use std::path::Path;
use std::sync::Mutex;

/// Appends JSON lines to one file from many threads (the `runs.jsonl` of every experiment).
pub struct JsonlSink {
    file: Mutex<std::fs::File>,
}

impl JsonlSink {
    /// Creates (truncates) the file.
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        let file =
            std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
        Ok(Self {
            file: Mutex::new(file),
        })
    }

    /// Writes one value as one line.
    pub fn write(&self, value: &serde_json::Value) -> anyhow::Result<()> {
        let mut f = self.file.lock().expect("log lock");
        writeln!(f, "{value}")?;
        Ok(())
    }
}

/// What identifies a run in an experiment's JSONL log.
pub struct RunTag<'a> {
    /// The problem (objective) name.
    pub problem: &'a str,
    /// The method's table label.
    pub method: &'a str,
    /// The repeat index.
    pub repeat: usize,
}

/// Mean and sample standard deviation (SD 0 for one value, both NaN for none).
pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (m, 0.0);
    }
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt())
}

/// Median (NaN for none).
pub fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// `mean±sd` with a precision that suits the magnitude (`–` when the mean is not finite).
pub fn pm(m: f64, s: f64) -> String {
    if !m.is_finite() {
        return "–".into();
    }
    let digits = if m.abs() >= 100.0 {
        1
    } else if m.abs() >= 1.0 {
        2
    } else {
        3
    };
    format!("{m:.digits$}±{s:.digits$}")
}

/// A markdown table from a header and rows.
pub fn md_table(header: &[String], rows: &[Vec<String>]) -> String {
    let mut s = format!(
        "| {} |\n|{}\n",
        header.join(" | "),
        "---|".repeat(header.len())
    );
    for r in rows {
        s.push_str(&format!("| {} |\n", r.join(" | ")));
    }
    s
}

/// The same table as CSV (RFC 4180 quoting: cells with commas, quotes or line breaks are
/// quoted, inner quotes doubled).
pub fn csv_table(header: &[String], rows: &[Vec<String>]) -> String {
    let cell = |c: &String| {
        if c.contains([',', '"', '\n']) {
            format!("\"{}\"", c.replace('"', "\"\""))
        } else {
            c.clone()
        }
    };
    let line = |r: &[String]| r.iter().map(cell).collect::<Vec<_>>().join(",");
    let mut s = line(header);
    s.push('\n');
    for r in rows {
        s.push_str(&line(r));
        s.push('\n');
    }
    s
}

/// Writes [`csv_table`] to `path`.
pub fn write_csv(path: &Path, header: &[String], rows: &[Vec<String>]) -> anyhow::Result<()> {
    std::fs::write(path, csv_table(header, rows))
        .with_context(|| format!("writing {}", path.display()))
}

/// Writes `text` to `path` through `<path>.tmp` and a rename, so a reader (or a process killed
/// mid-write) sees the old file or the new one, never a torn one (the ch6 job files, the ch8
/// run checkpoints).
pub fn write_atomic(path: &Path, text: &str) -> anyhow::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_match_hand_values() {
        let (m, s) = mean_sd(&[1.0, 2.0, 3.0, 6.0]);
        assert_eq!(m, 3.0);
        assert!((s - (14.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(mean_sd(&[5.0]), (5.0, 0.0));
        assert!(mean_sd(&[]).0.is_nan());
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        assert_eq!(pm(123.456, 1.0), "123.5±1.0");
        assert_eq!(pm(0.5, 0.25), "0.500±0.250");
        assert_eq!(pm(f64::NAN, 0.0), "–");
    }

    #[test]
    fn csv_quotes_cells_that_need_it() {
        let h = vec!["a".to_string(), "b".to_string()];
        let rows = vec![vec!["1,5".to_string(), "say \"hi\"".to_string()]];
        assert_eq!(csv_table(&h, &rows), "a,b\n\"1,5\",\"say \"\"hi\"\"\"\n");
        assert_eq!(
            md_table(&h, &rows),
            "| a | b |\n|---|---|\n| 1,5 | say \"hi\" |\n"
        );
    }
}
