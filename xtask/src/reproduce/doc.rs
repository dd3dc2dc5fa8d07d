//! `cargo xtask reproduce-doc ch6|ch8 --results <dir>`: assembles `docs/reproduction/<ch>.md`
//! from the per-experiment `report.md` files that `cargo xtask reproduce` wrote under
//! `<dir>/<chapter>/<exp>/`, without rerunning anything.
//!
//! The generated file has a header table (experiment, profile, build, wall time, claims passed,
//! one row per experiment, read from each report's header line and claims table), then every
//! report with its title demoted to a `##` section. Experiments whose report is absent keep
//! the row and the section of the file being replaced, and the free-text notes between that
//! file's header table and its first section are carried over verbatim (they are written by
//! hand, e.g. what a quick budget cannot show).

use super::{ch6, ch8};
use anyhow::{bail, Context};
use clap::Args;
use std::path::{Path, PathBuf};

/// Arguments of `cargo xtask reproduce-doc`.
#[derive(Debug, Clone, Args)]
pub struct ReproduceDocArgs {
    /// Chapter whose document to assemble (`ch6` or `ch8`).
    pub chapter: String,
    /// The folder `reproduce --out` wrote to (holds `<chapter>/<exp>/report.md`).
    #[arg(long, default_value = "results")]
    pub results: PathBuf,
    /// The file to write (default `docs/reproduction/<chapter>.md`). Its rows and sections for
    /// experiments without a report under `--results` are kept.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// What an experiment's `report.md` says about its run.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportSummary {
    /// Experiment id as in the document, e.g. `E1`.
    pub exp: String,
    /// The report's title without the leading `#`.
    pub title: String,
    /// Profile name (`Quick`, `Smoke`, `Full`), or `?` if the header does not say.
    pub profile: String,
    /// Build id of the binary that wrote it (`Build `…`` in the header), or `–` for reports
    /// written before the header carried one.
    pub build: String,
    /// Wall time in seconds, if the header has one.
    pub wall_s: Option<f64>,
    /// Claims that passed.
    pub passed: usize,
    /// Claims in the report's claims table.
    pub total: usize,
    /// The report with its title demoted to `##`, ending in one newline.
    pub section: String,
}

/// The text between `start` and the next backtick after it, e.g. `Profile `Quick`` → `Quick`.
fn quoted_after<'a>(text: &'a str, start: &str) -> Option<&'a str> {
    let i = text.find(start)? + start.len();
    let rest = &text[i..];
    let end = rest.find('`')?;
    Some(&rest[..end])
}

/// The options of a "Regenerate with" command beyond chapter, profile and seed (`--methods
/// '…' --repeats 5`, …), so the header table says when a run was not the plain profile.
fn run_options(command: &str) -> String {
    let Some(i) = command.find(" --seed ") else {
        return String::new();
    };
    let after_seed = &command[i + " --seed ".len()..];
    after_seed
        .split_once(' ')
        .map_or("", |(_, rest)| rest)
        .trim()
        .to_string()
}

/// Parses one `report.md` (the [`super::write_report`] layout).
pub fn parse_report(exp: &str, text: &str) -> anyhow::Result<ReportSummary> {
    let title_line = text
        .lines()
        .find(|l| l.starts_with("# "))
        .with_context(|| format!("{exp}: report has no `# ` title line"))?;
    let title = title_line[2..].trim().to_string();
    let profile = quoted_after(text, "Profile `")
        .unwrap_or("?")
        .to_lowercase();
    let options = quoted_after(text, "Regenerate with `")
        .map(run_options)
        .unwrap_or_default();
    let profile = if options.is_empty() {
        profile
    } else {
        format!("{profile} ({options})")
    };
    let build = quoted_after(text, "Build `").unwrap_or("–").to_string();
    let wall_s = text.find("wall time ").and_then(|i| {
        let rest = &text[i + "wall time ".len()..];
        let num: String = rest
            .chars()
            .take_while(|c| c.is_ascii_digit() || *c == '.')
            .collect();
        num.parse::<f64>().ok()
    });
    let (mut passed, mut total) = (0, 0);
    for l in text.lines().map(str::trim_end) {
        if l.starts_with('|') && (l.ends_with("| PASS |") || l.ends_with("| FAIL |")) {
            total += 1;
            passed += usize::from(l.ends_with("| PASS |"));
        }
    }
    let mut section = String::new();
    let mut demoted = false;
    for l in text.lines() {
        if !demoted && l == title_line {
            section.push_str(&format!("#{l}\n"));
            demoted = true;
        } else {
            section.push_str(l);
            section.push('\n');
        }
    }
    let section = format!("{}\n", section.trim_end());
    Ok(ReportSummary {
        exp: exp.to_string(),
        title,
        profile,
        build,
        wall_s,
        passed,
        total,
        section,
    })
}

/// The header row of a summary: `| E1: … | quick | build | 1013 s | 1/3 |`.
fn summary_row(s: &ReportSummary) -> String {
    let what = s
        .title
        .split_once(" — ")
        .map_or(s.title.as_str(), |(_, rest)| rest);
    let what = what.strip_prefix(&format!("{}: ", s.exp)).unwrap_or(what);
    let wall = s.wall_s.map_or("–".to_string(), |w| format!("{w:.0} s"));
    format!(
        "| {} ({what}) | {} | {} | {wall} | {}/{} |",
        s.exp, s.profile, s.build, s.passed, s.total
    )
}

/// The experiment id (`E1`, `E10`, …) a header-table row or a section title is about: the
/// first `E<digits>` word, or one of the `extras` ids that starts there (the extra runs, e.g.
/// `E6EBO`, `E6EBO-TABLE-EPS`; longest first), so that an extra run's row and section are
/// not taken for its base experiment's.
fn exp_key(line: &str, extras: &[String]) -> Option<String> {
    let bytes = line.as_bytes();
    (0..bytes.len()).find_map(|i| {
        let boundary = i == 0 || !bytes[i - 1].is_ascii_alphanumeric();
        if boundary && bytes[i] == b'E' {
            let digits: String = line[i + 1..]
                .chars()
                .take_while(char::is_ascii_digit)
                .collect();
            if digits.is_empty() {
                return None;
            }
            let mut extras: Vec<&String> = extras.iter().collect();
            extras.sort_by_key(|k| std::cmp::Reverse(k.len()));
            for k in extras {
                if line[i..].starts_with(k.as_str())
                    && line[i + k.len()..]
                        .chars()
                        .next()
                        .is_none_or(|c| !c.is_ascii_alphanumeric() && c != '-')
                {
                    return Some(k.clone());
                }
            }
            let after = line[i + 1 + digits.len()..].chars().next();
            if after.is_none_or(|c| !c.is_ascii_alphanumeric()) {
                return Some(format!("E{digits}"));
            }
        }
        None
    })
}

/// The runs a chapter's document has, in order, as `(--exp value, document key)`: the
/// chapter's experiments, each followed by the extra runs named after it (ch8's `e6ebo`,
/// `e6ebo-table-eps` after `e6`); the keys are the values in upper case.
pub fn doc_runs(experiments: &[(&str, &str)], extra: &[(&str, &str)]) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for (exp, _) in experiments {
        out.push((exp.to_string(), exp.to_uppercase()));
        for (x, _) in extra {
            // An extra run belongs to the experiment `e<digits>` its id starts with
            // (`e6ebo` → `e6`, never `e60`).
            let base_len = x
                .char_indices()
                .skip(1)
                .find(|(_, c)| !c.is_ascii_digit())
                .map_or(x.len(), |(i, _)| i);
            if &x[..base_len] == *exp && base_len < x.len() {
                out.push((x.to_string(), x.to_uppercase()));
            }
        }
    }
    out
}

/// The parts of an existing chapter document that are kept.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct ExistingDoc {
    /// Header-table rows by experiment id.
    pub rows: Vec<(String, String)>,
    /// Hand-written text between the header table and the first section.
    pub notes: String,
    /// `##` sections by experiment id.
    pub sections: Vec<(String, String)>,
}

/// Splits an existing document into header rows, notes and sections (`extras`: the extra
/// runs' keys, see [`exp_key`]).
pub fn parse_existing(text: &str, extras: &[String]) -> ExistingDoc {
    let lines: Vec<&str> = text.lines().collect();
    let mut doc = ExistingDoc::default();
    let first_section = lines
        .iter()
        .position(|l| l.starts_with("## "))
        .unwrap_or(lines.len());
    let table_start = lines[..first_section]
        .iter()
        .position(|l| l.starts_with("| experiment"));
    if let Some(t) = table_start {
        let mut i = t + 2; // header and separator lines
        while i < first_section && lines[i].starts_with('|') {
            if let Some(k) = exp_key(lines[i], extras) {
                doc.rows.push((k, lines[i].to_string()));
            }
            i += 1;
        }
        doc.notes = lines[i..first_section].join("\n").trim().to_string();
    }
    let mut current: Option<(String, Vec<&str>)> = None;
    for l in &lines[first_section..] {
        if l.starts_with("## ") {
            if let Some((k, body)) = current.take() {
                doc.sections.push((k, body.join("\n")));
            }
            current = exp_key(l, extras).map(|k| (k, vec![*l]));
        } else if let Some((_, body)) = current.as_mut() {
            body.push(l);
        }
    }
    if let Some((k, body)) = current {
        doc.sections.push((k, body.join("\n")));
    }
    doc
}

/// The full document for `chapter` ("Chapter 6"/"Chapter 8"): `experiments` in order, each
/// from its report if one is given, else from `existing`; experiments in neither are left out.
pub fn assemble(
    chapter_title: &str,
    results_dir: &str,
    experiments: &[(String, Option<ReportSummary>)],
    existing: &ExistingDoc,
) -> String {
    let mut md = format!(
        "# {chapter_title} reproduction report (generated)\n\n\
         Assembled by `cargo xtask reproduce-doc` from per-experiment reports \
         `<results>/<chapter>/<exp>/report.md`, each section naming the report it came from \
         (the last assembly read `{results_dir}`); rows and sections of experiments without a \
         report there are kept from the previous version of this file. Every sub-seed derives \
         from the master seed named in each section.\n\n\
         | experiment | profile | build | wall time | claims passed |\n\
         |---|---|---|---|---|\n"
    );
    let old_row = |k: &str| existing.rows.iter().find(|(e, _)| e == k).map(|r| &r.1);
    let old_section = |k: &str| existing.sections.iter().find(|(e, _)| e == k).map(|r| &r.1);
    for (exp, report) in experiments {
        match (report, old_row(exp)) {
            (Some(r), _) => md.push_str(&format!("{}\n", summary_row(r))),
            (None, Some(row)) => md.push_str(&format!("{row}\n")),
            (None, None) => {}
        }
    }
    if !existing.notes.is_empty() {
        md.push_str(&format!("\n{}\n", existing.notes));
    }
    for (exp, report) in experiments {
        match (report, old_section(exp)) {
            (Some(r), _) => md.push_str(&format!("\n{}", r.section)),
            (None, Some(s)) => md.push_str(&format!("\n{}\n", s.trim_end())),
            (None, None) => {}
        }
    }
    md
}

/// `section` with a line naming the report it was read from right after its title, so a
/// section kept through later assemblies from other folders still says where it came from.
fn with_source_line(section: &str, report: &Path) -> String {
    let source = format!("*Section read from `{}`.*\n", report.display());
    match section.split_once('\n') {
        Some((title, body)) => format!("{title}\n\n{source}{body}"),
        None => format!("{section}\n\n{source}"),
    }
}

/// Runs `reproduce-doc`.
pub fn run(args: &ReproduceDocArgs) -> anyhow::Result<()> {
    type Exps = &'static [(&'static str, &'static str)];
    let (title, experiments, extra): (&str, Exps, Exps) = match args.chapter.as_str() {
        "ch6" => ("Chapter 6", ch6::EXPERIMENTS, &[]),
        "ch8" => ("Chapter 8", ch8::EXPERIMENTS, ch8::EXTRA_RUNS),
        other => bail!("reproduce-doc knows ch6 and ch8, not {other:?}"),
    };
    let runs = doc_runs(experiments, extra);
    let extras: Vec<String> = extra.iter().map(|(x, _)| x.to_uppercase()).collect();
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| Path::new("docs/reproduction").join(format!("{}.md", args.chapter)));
    let existing = match std::fs::read_to_string(&out) {
        Ok(t) => parse_existing(&t, &extras),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => ExistingDoc::default(),
        Err(e) => return Err(e).with_context(|| format!("reading {}", out.display())),
    };
    let mut found = Vec::new();
    for (exp, key) in runs {
        let path = args
            .results
            .join(&args.chapter)
            .join(&exp)
            .join("report.md");
        let report = match std::fs::read_to_string(&path) {
            Ok(t) => {
                let mut r = parse_report(&key, &t).with_context(|| path.display().to_string())?;
                r.section = with_source_line(&r.section, &path);
                Some(r)
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
        };
        found.push((key, report));
    }
    let fresh = found.iter().filter(|(_, r)| r.is_some()).count();
    let md = assemble(
        title,
        &args.results.display().to_string(),
        &found,
        &existing,
    );
    if let Some(parent) = out.parent() {
        std::fs::create_dir_all(parent)?;
    }
    std::fs::write(&out, md).with_context(|| format!("writing {}", out.display()))?;
    let kept: Vec<&str> = found
        .iter()
        .filter(|(k, r)| r.is_none() && existing.sections.iter().any(|(e, _)| e == k))
        .map(|(k, _)| k.as_str())
        .collect();
    println!(
        "wrote {}: {fresh} experiment report(s) from {}, kept {kept:?} from the previous file",
        out.display(),
        args.results.display()
    );
    Ok(())
}

/// The id of the running build for report headers: the commit the binary was built from
/// (`git rev-parse --short HEAD` at build time, xtask/build.rs), with `+dirty` when tracked
/// files differed from it, or `unknown` outside a git checkout. Read at build time, not at run
/// time: a long run started before a commit still names the code it ran.
pub fn build_id() -> String {
    env!("XTASK_BUILD_ID").to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fake_report(exp: &str, title: &str, wall: f64, claims: &[bool], build: bool) -> String {
        let mut s = format!(
            "# Chapter 8 — {exp}: {title}\n\nProfile `Quick`, master seed `20200`, wall time \
             {wall:.2} s.{} Regenerate with `cargo xtask reproduce ch8`.\n\n### Table\n\n\
             | a | b |\n|---|---|\n| 1 | 2 |\n\n\
             | claim | reference | ours | rule | result |\n|---|---|---|---|---|\n",
            if build { " Build `abc1234`." } else { "" }
        );
        for (i, &p) in claims.iter().enumerate() {
            s.push_str(&format!(
                "| c{i} | r | o | rule | {} |\n",
                if p { "PASS" } else { "FAIL" }
            ));
        }
        s
    }

    #[test]
    fn assembles_a_doc_from_two_fake_reports_and_keeps_absent_ones() {
        let dir = std::env::temp_dir().join(format!("reproduce-doc-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        for (exp, title, wall, claims, build) in [
            (
                "e1",
                "decomposition recovery (Tables 8.1–8.3)",
                1012.85,
                &[true, false, false][..],
                true,
            ),
            ("e9", "EBO partitions in 2-D", 2.4, &[true, true][..], false),
        ] {
            let d = dir.join("res/ch8").join(exp);
            std::fs::create_dir_all(&d).unwrap();
            std::fs::write(
                d.join("report.md"),
                fake_report(&exp.to_uppercase(), title, wall, claims, build),
            )
            .unwrap();
        }
        // A previous document with an E1 row (to be replaced), an E4 row and section (to be
        // kept, no report for it), and hand-written notes.
        let old = "# Chapter 8 reproduction report (generated)\n\nold intro\n\n\
                   | experiment | profile | build | wall time | claims passed |\n\
                   |---|---|---|---|---|\n\
                   | E1 (Tables 8.1-8.3) | quick | 40b94ff | 999 s | 0/3 |\n\
                   | E4 (Fig. 8-12) | quick | 40b94ff | 559 s | 4/5 |\n\n\
                   Notes written by hand.\n\n\
                   ## Chapter 8 — E1: old E1 text\n\nstale\n\n\
                   ## Chapter 8 — E4: scalability (Fig. 8-12)\n\nE4 body kept\n";
        let out = dir.join("ch8.md");
        std::fs::write(&out, old).unwrap();
        run(&ReproduceDocArgs {
            chapter: "ch8".into(),
            results: dir.join("res"),
            out: Some(out.clone()),
        })
        .unwrap();
        let md = std::fs::read_to_string(&out).unwrap();
        let rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| E")).collect();
        assert_eq!(
            rows,
            [
                "| E1 (decomposition recovery (Tables 8.1–8.3)) | quick | abc1234 | 1013 s | 1/3 |",
                "| E4 (Fig. 8-12) | quick | 40b94ff | 559 s | 4/5 |",
                "| E9 (EBO partitions in 2-D) | quick | – | 2 s | 2/2 |",
            ]
        );
        assert!(md.contains("Notes written by hand."));
        assert!(!md.contains("old intro") && !md.contains("stale"));
        let sections: Vec<&str> = md.lines().filter(|l| l.starts_with("## ")).collect();
        assert_eq!(
            sections,
            [
                "## Chapter 8 — E1: decomposition recovery (Tables 8.1–8.3)",
                "## Chapter 8 — E4: scalability (Fig. 8-12)",
                "## Chapter 8 — E9: EBO partitions in 2-D",
            ]
        );
        assert!(md.contains("E4 body kept"));
        // Each fresh section names its report; the kept one has no such line of its own.
        let e1_source = format!(
            "*Section read from `{}`.*",
            dir.join("res/ch8/e1/report.md").display()
        );
        assert!(md.contains(&e1_source), "{md}");
        assert_eq!(md.matches("*Section read from").count(), 2);
        // The reports' own sub-headings and tables come through unchanged.
        assert_eq!(md.matches("### Table").count(), 2);
        assert_eq!(md.matches("| c1 | r | o | rule | FAIL |").count(), 1);
        // Assembling again from the same reports gives the same file.
        run(&ReproduceDocArgs {
            chapter: "ch8".into(),
            results: dir.join("res"),
            out: Some(out.clone()),
        })
        .unwrap();
        assert_eq!(std::fs::read_to_string(&out).unwrap(), md);
        assert!(run(&ReproduceDocArgs {
            chapter: "ch7".into(),
            results: dir.join("res"),
            out: Some(out),
        })
        .is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// `e6ebo`'s report (`<results>/ch8/e6ebo/report.md`) gets its own row and section right
    /// after E6's, and a later assembly without it keeps both from the previous file without
    /// mixing them up with E6's.
    #[test]
    fn the_e6ebo_report_gets_its_own_row_and_section() {
        let dir = std::env::temp_dir().join(format!("reproduce-doc-e6ebo-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        for (exp, title, claims) in [
            ("e6", "push 14-D with EBO (Fig. 8-14)", &[true, false][..]),
            ("e6ebo", "push 14-D with EBO (Fig. 8-14)", &[true][..]),
            ("e7", "rover 60-D with EBO (Fig. 8-16)", &[true][..]),
        ] {
            let d = dir.join("res/ch8").join(exp);
            std::fs::create_dir_all(&d).unwrap();
            let text = fake_report(&exp.to_uppercase(), title, 3.0, claims, true)
                .replace("### Table", &format!("### Table of {exp}"));
            std::fs::write(d.join("report.md"), text).unwrap();
        }
        let out = dir.join("ch8.md");
        let assemble_from = |results: &std::path::Path| {
            run(&ReproduceDocArgs {
                chapter: "ch8".into(),
                results: results.to_path_buf(),
                out: Some(out.clone()),
            })
            .unwrap();
            std::fs::read_to_string(&out).unwrap()
        };
        let md = assemble_from(&dir.join("res"));
        let rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| E")).collect();
        assert_eq!(
            rows,
            [
                "| E6 (push 14-D with EBO (Fig. 8-14)) | quick | abc1234 | 3 s | 1/2 |",
                "| E6EBO (push 14-D with EBO (Fig. 8-14)) | quick | abc1234 | 3 s | 1/1 |",
                "| E7 (rover 60-D with EBO (Fig. 8-16)) | quick | abc1234 | 3 s | 1/1 |",
            ]
        );
        let sections: Vec<&str> = md.lines().filter(|l| l.starts_with("## ")).collect();
        assert_eq!(
            sections,
            [
                "## Chapter 8 — E6: push 14-D with EBO (Fig. 8-14)",
                "## Chapter 8 — E6EBO: push 14-D with EBO (Fig. 8-14)",
                "## Chapter 8 — E7: rover 60-D with EBO (Fig. 8-16)",
            ]
        );
        let e6ebo_at = md.find("## Chapter 8 — E6EBO").unwrap();
        assert!(
            md[e6ebo_at..].find("### Table of e6ebo").unwrap()
                < md[e6ebo_at..].find("## Chapter 8 — E7").unwrap()
        );
        // No reports now: every row and section is kept as it was, each section still naming
        // the report it came from; only the header names the folder read last.
        std::fs::create_dir_all(dir.join("empty")).unwrap();
        let last_read = |d: &str| format!("last assembly read `{}`", dir.join(d).display());
        assert_eq!(
            assemble_from(&dir.join("empty")),
            md.replacen(&last_read("res"), &last_read("empty"), 1)
        );
        // A new e6ebo report alone replaces the E6EBO row and section only.
        let d = dir.join("new/ch8/e6ebo");
        std::fs::create_dir_all(&d).unwrap();
        let text = fake_report(
            "E6EBO",
            "push 14-D with EBO (Fig. 8-14)",
            9.0,
            &[false],
            true,
        )
        .replace("### Table", "### Table of the new e6ebo");
        std::fs::write(d.join("report.md"), text).unwrap();
        let md2 = assemble_from(&dir.join("new"));
        assert!(md2
            .contains("| E6EBO (push 14-D with EBO (Fig. 8-14)) | quick | abc1234 | 9 s | 0/1 |"));
        assert!(
            md2.contains("| E6 (push 14-D with EBO (Fig. 8-14)) | quick | abc1234 | 3 s | 1/2 |")
        );
        assert!(md2.contains("### Table of the new e6ebo") && md2.contains("### Table of e6\n"));
        assert!(!md2.contains("### Table of e6ebo"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The header's profile cell names the options a run was regenerated with.
    #[test]
    fn profile_cell_names_the_run_options() {
        let plain = fake_report("E1", "t", 1.0, &[true], true);
        assert_eq!(parse_report("E1", &plain).unwrap().profile, "quick");
        let with = plain.replace(
            "reproduce ch8`",
            "reproduce ch6 --profile full --seed 20200 --methods 'UCB,MES-G 1' --repeats 20`",
        );
        let s = parse_report("E1", &with).unwrap();
        assert_eq!(s.profile, "quick (--methods 'UCB,MES-G 1' --repeats 20)");
        assert!(summary_row(&s).contains("| quick (--methods 'UCB,MES-G 1' --repeats 20) |"));
        let seed_only = plain.replace("reproduce ch8`", "reproduce ch6 --profile full --seed 7`");
        assert_eq!(parse_report("E1", &seed_only).unwrap().profile, "quick");
    }

    #[test]
    fn experiment_keys() {
        assert_eq!(
            exp_key("| E10 (§1.5, §4) | quick |", &[]).as_deref(),
            Some("E10")
        );
        assert_eq!(exp_key("## Chapter 8 — E1: x", &[]).as_deref(), Some("E1"));
        assert_eq!(exp_key("| EBO only |", &[]), None);
        let extras = ["E6EBO".to_string(), "E6EBO-TABLE-EPS".to_string()];
        for (line, key) in [
            (
                "## Chapter 8 — E6EBO: push 14-D with EBO (Fig. 8-14)",
                Some("E6EBO"),
            ),
            (
                "## Chapter 8 — E6EBO-TABLE-EPS: push",
                Some("E6EBO-TABLE-EPS"),
            ),
            ("| E6EBO (push) | full |", Some("E6EBO")),
            // A row about E6 that mentions the extra run is still E6's.
            (
                "| E6 (push) | quick (and `--exp e6ebo`, E6EBO) |",
                Some("E6"),
            ),
            ("## Chapter 8 — E6: push 14-D", Some("E6")),
            ("| E6EBOX |", None),
        ] {
            assert_eq!(exp_key(line, &extras).as_deref(), key, "{line}");
        }
        // Without the extras an extra run's title is no experiment's.
        assert_eq!(exp_key("## Chapter 8 — E6EBO: push", &[]), None);
        let runs = doc_runs(ch8::EXPERIMENTS, ch8::EXTRA_RUNS);
        let e6 = runs.iter().position(|r| r.0 == "e6").unwrap();
        assert_eq!(runs[e6 + 1], ("e6ebo".to_string(), "E6EBO".to_string()));
        assert_eq!(runs[e6 + 2].1, "E6EBO-TABLE-EPS");
        assert_eq!(runs[e6 + 3].0, "e7");
        assert_eq!(runs.len(), ch8::EXPERIMENTS.len() + ch8::EXTRA_RUNS.len());
    }
}
