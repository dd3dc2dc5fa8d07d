//! `cargo xtask reproduce <chapter> [--profile smoke|quick|full]`: the shared plumbing
//! (profiles, seeds, results folders, reports, progress bars) and one module per chapter.

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use serde::Serialize;
use std::path::{Path, PathBuf};

pub mod ch2;
pub mod ch6;
pub mod ch8;
pub mod doc;
pub mod keys;
pub mod lock;
pub mod table;
pub mod workers;

/// Every chapter `reproduce` knows, with a one-line description.
pub const CHAPTERS: &[(&str, &str)] = &[
    ("ch2", "GP prior and posterior (thesis Fig. 2-1)"),
    ("ch6", "max-value BO: MES, EST, Add-MES (experiments E0-E6)"),
    (
        "ch8",
        "scaling BO: SKL and EBO (experiments E1-E10; e6ebo, e6ebo-table-eps on request)",
    ),
];

/// `(--exp value, description)` pairs of a chapter.
type Listing = &'static [(&'static str, &'static str)];

/// What `cargo xtask list` prints: every chapter, its experiments (the `--exp` values) and the
/// extra runs that `all` leaves out.
pub fn listing() -> String {
    let mut out = String::new();
    for (chapter, what) in CHAPTERS {
        out.push_str(&format!("{chapter:6} {what}\n"));
        let (experiments, extra): (Listing, Listing) = match *chapter {
            "ch6" => (ch6::EXPERIMENTS, &[]),
            "ch8" => (ch8::EXPERIMENTS, ch8::EXTRA_RUNS),
            _ => (&[], &[]),
        };
        for (exp, what) in experiments {
            out.push_str(&format!("  --exp {exp:11} {what}\n"));
        }
        for (exp, what) in extra {
            out.push_str(&format!("  --exp {exp:11} {what} (not part of `all`)\n"));
        }
    }
    out
}

/// How much compute a reproduction spends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// Seconds to a few minutes; what CI runs.
    Smoke,
    /// Minutes: faithful but smaller.
    Quick,
    /// The thesis' budgets.
    Full,
}

/// Arguments of `cargo xtask reproduce`.
#[derive(Debug, Clone, Args)]
pub struct ReproduceArgs {
    /// Chapter to reproduce (`ch2`, ..., or `all`).
    pub chapter: String,
    /// Compute profile.
    #[arg(long, value_enum, default_value_t = Profile::Quick)]
    pub profile: Profile,
    /// Experiment within the chapter (default: all of them).
    #[arg(long)]
    pub exp: Option<String>,
    /// Master seed; every random choice of the run derives from it.
    #[arg(long, default_value_t = 20200)]
    pub seed: u64,
    /// Folder under which `<chapter>/<experiment>/` is written.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// Hide progress bars (they are also hidden when stderr is not a terminal).
    #[arg(long)]
    pub quiet: bool,
    /// Run only these method rows (ch6, and ch8 E5-E7): comma-separated table labels as
    /// printed in the reports, e.g. `UCB,EI,MES-G` (ch6 E2-E4), `EI,MES-G 100` (ch6 E1) or
    /// `CEM,TuRBO-1` (ch8 E6). The other rows are reported as left out, and claims that need
    /// one of them as not run.
    #[arg(long)]
    pub methods: Option<String>,
    /// Repeats instead of the profile's (ch6 E1-E4, ch8 E5-E7; ch8 E1-E3 and E8: a prefix of
    /// the profile's repeats or functions per D), e.g. fewer at `--profile full` when its
    /// budget does not fit; the report says so (ch8 E1-E3/E8: cells "k of n", claims NOT RUN).
    /// Seeds are per repeat, so a later run with more repeats into the same `--out` extends
    /// the earlier one.
    #[arg(long)]
    pub repeats: Option<usize>,
    /// Use the latent predictive variance `v_f` in every acquisition instead of the noisy
    /// `v_f + σ²` of the reference code (ch6 only; an [A] variant, not the thesis protocol:
    /// with a large fitted noise the noisy variance makes re-querying the incumbent look
    /// worthwhile). The report says so.
    #[arg(long)]
    pub latent_variance: bool,
    /// Split-merge Metropolis–Hastings proposals per Gibbs sweep in ch8 E1 (gp-core's opt-in
    /// move, not in the thesis; default 0 = the thesis' single-site sampler): tests whether
    /// E1's large-N cells are chains stuck in coarse modes. The report says so.
    #[arg(long, default_value_t = 0)]
    pub split_merge: usize,
    /// ch8 E1 only: draw the §5.1 functions without the extra unit noise `ε'` on the support
    /// values (`y_s = chol(K_ss)ᵀ ε` instead of the reference code's `chol(K_ss)ᵀ ε + ε'`), so
    /// the function is a draw of the additive GP the sampler assumes ([A] variant). The report
    /// says so.
    #[arg(long)]
    pub noise_free_support: bool,
}

impl ReproduceArgs {
    /// A quiet smoke-profile run of `chapter`'s `exp` (`None`: all) with every other flag at
    /// its default, for tests (they override the flags they exercise).
    #[cfg(test)]
    pub(crate) fn smoke(
        chapter: &str,
        exp: Option<&str>,
        seed: u64,
        out: &std::path::Path,
    ) -> Self {
        ReproduceArgs {
            chapter: chapter.into(),
            profile: Profile::Smoke,
            exp: exp.map(str::to_string),
            seed,
            out: out.to_path_buf(),
            quiet: true,
            methods: None,
            repeats: None,
            latent_variance: false,
            split_merge: 0,
            noise_free_support: false,
        }
    }

    /// The labels of `--methods`, trimmed, empty entries dropped (`None`: every method).
    pub fn method_filter(&self) -> Option<Vec<String>> {
        self.methods.as_ref().map(|list| {
            list.split(',')
                .map(|s| s.trim().to_string())
                .filter(|s| !s.is_empty())
                .collect()
        })
    }
}

/// Why a method row (ch6) or arm (ch8) did not run when `--methods` left it out.
pub const LEFT_OUT: &str = "left out by `--methods`";

/// Runs the chapter(s) named in `args`.
pub fn run(args: &ReproduceArgs) -> anyhow::Result<()> {
    let chapters: Vec<&str> = if args.chapter == "all" {
        CHAPTERS.iter().map(|(c, _)| *c).collect()
    } else {
        vec![args.chapter.as_str()]
    };
    // ch6 takes both everywhere; ch8 in its suite experiments (E5-E7), named explicitly.
    let ch8_suites = args.chapter == "ch8"
        && args.exp.as_deref().is_some_and(|list| {
            list.split(',')
                .all(|e| matches!(e.trim().to_lowercase().as_str(), "e5" | "e6" | "e7"))
        });
    let suite_option_ok = args.chapter == "ch6" || ch8_suites;
    let repeats_ok =
        args.chapter == "ch6" || (args.chapter == "ch8" && ch8::takes_repeats(args.exp.as_deref()));
    if args.repeats == Some(0) {
        bail!("--repeats must be at least 1");
    }
    if args.methods.is_some() && !suite_option_ok {
        bail!(
            "--methods is a ch6 option and a ch8 E5-E7 option (`--exp e5|e6|e7`); it cannot be \
             used with {} {}",
            args.chapter,
            args.exp.as_deref().unwrap_or("(all experiments)")
        );
    }
    if args.latent_variance && chapters.iter().any(|c| *c != "ch6") {
        bail!(
            "--latent-variance is a ch6 option; it cannot be used with {}",
            args.chapter
        );
    }
    if (args.split_merge > 0 || args.noise_free_support)
        && (chapters.iter().any(|c| *c != "ch8") || args.exp.as_deref().is_some_and(|e| e != "e1"))
    {
        bail!(
            "--split-merge and --noise-free-support are ch8 E1 options (`reproduce ch8 --exp e1`); \
             they cannot be used with {} {}",
            args.chapter,
            args.exp.as_deref().unwrap_or("(all experiments)")
        );
    }
    if args.repeats.is_some() && !repeats_ok {
        bail!(
            "--repeats is a ch6 option and a ch8 option of {} (`--exp` naming only those); it \
             cannot be used with {} {}",
            ch8::REPEATS_EXPERIMENTS.join(", "),
            args.chapter,
            args.exp.as_deref().unwrap_or("(all experiments)")
        );
    }
    let mut failed = Vec::new();
    for chapter in chapters {
        let outcome = match chapter {
            "ch2" => ch2::run(args)?,
            "ch6" => ch6::run(args)?,
            "ch8" => ch8::run(args)?,
            other => bail!("unknown chapter {other:?}; `cargo xtask list` shows the known ones"),
        };
        if !outcome.all_pass() {
            failed.push(chapter.to_string());
        }
    }
    if failed.is_empty() {
        Ok(())
    } else {
        bail!(
            "claims FAILED in {}: see their report.md",
            failed.join(", ")
        )
    }
}

/// One claim of a chapter checked against our numbers.
#[derive(Debug, Clone, Serialize)]
pub struct Claim {
    /// What is claimed (from the spec).
    pub claim: String,
    /// The thesis' value, or the reference value we compare to.
    pub reference: String,
    /// Our value.
    pub ours: String,
    /// The rule that decides PASS/FAIL.
    pub rule: String,
    /// Whether the rule holds.
    pub pass: bool,
}

/// What a chapter run produced.
#[derive(Debug, Default)]
pub struct Outcome {
    /// Every checked claim.
    pub claims: Vec<Claim>,
}

impl Outcome {
    /// True when every claim passed.
    pub fn all_pass(&self) -> bool {
        self.claims.iter().all(|c| c.pass)
    }
}

/// `results/<chapter>/<experiment>/`, created.
pub fn experiment_dir(
    args: &ReproduceArgs,
    chapter: &str,
    experiment: &str,
) -> anyhow::Result<PathBuf> {
    let dir = args.out.join(chapter).join(experiment);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}

/// Derives the seed of a sub-task from the master seed (SplitMix64 of `master ⊕ tag`), so that
/// every (experiment, repeat, method) stream is fixed by the one master seed.
pub fn sub_seed(master: u64, tag: &str, index: u64) -> u64 {
    let mut h: u64 = master ^ 0x9E37_79B9_7F4A_7C15;
    for b in tag.bytes().chain(index.to_le_bytes()) {
        h ^= b as u64;
        h = h.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = h;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        h = z ^ (z >> 31);
    }
    h
}

/// A progress bar that stays silent when asked or when stderr is not a terminal.
pub fn progress(args: &ReproduceArgs, len: u64, what: &str) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if args.quiet || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg:>12} [{bar:40}] {pos}/{len} {elapsed_precise}",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}

/// Writes `report.md`: a header with the run's settings, free text, and the claims table.
pub fn write_report(
    dir: &Path,
    title: &str,
    args: &ReproduceArgs,
    body: &str,
    claims: &[Claim],
    seconds: f64,
) -> anyhow::Result<()> {
    let rows: Vec<(Claim, Option<String>)> = claims.iter().map(|c| (c.clone(), None)).collect();
    write_report_rows(dir, title, args, body, &rows, seconds)
}

/// [`write_report`] where some claims could not be checked: a row `(claim, Some(why))` is
/// listed with its `ours` replaced by `why` and the result `NOT RUN` (neither PASS nor FAIL);
/// `claims.json` holds the checked claims only.
pub fn write_report_rows(
    dir: &Path,
    title: &str,
    args: &ReproduceArgs,
    body: &str,
    claims: &[(Claim, Option<String>)],
    seconds: f64,
) -> anyhow::Result<()> {
    let mut md = format!(
        "# {title}\n\nProfile `{:?}`, master seed `{}`, wall time {seconds:.2} s. Build `{}`. \
         Regenerate with `cargo xtask reproduce {} --profile {} --seed {}{}`.\n\n{body}\n\n",
        args.profile,
        args.seed,
        doc::build_id(),
        args.chapter,
        format!("{:?}", args.profile).to_lowercase(),
        args.seed,
        args.methods
            .as_ref()
            .map(|m| format!(" --methods '{m}'"))
            .unwrap_or_default()
            + &args
                .repeats
                .map(|r| format!(" --repeats {r}"))
                .unwrap_or_default()
            + if args.latent_variance {
                " --latent-variance"
            } else {
                ""
            }
            + &if args.split_merge > 0 {
                format!(" --split-merge {}", args.split_merge)
            } else {
                String::new()
            }
            + if args.noise_free_support {
                " --noise-free-support"
            } else {
                ""
            }
    );
    md.push_str("| claim | reference | ours | rule | result |\n|---|---|---|---|---|\n");
    for (c, not_run) in claims {
        let (ours, result) = match not_run {
            None => (c.ours.as_str(), if c.pass { "PASS" } else { "FAIL" }),
            Some(why) => (why.as_str(), "NOT RUN"),
        };
        md.push_str(&format!(
            "| {} | {} | {ours} | {} | {result} |\n",
            c.claim, c.reference, c.rule,
        ));
    }
    let path = dir.join("report.md");
    std::fs::write(&path, md).with_context(|| format!("writing {}", path.display()))?;
    let checked: Vec<&Claim> = claims
        .iter()
        .filter(|(_, n)| n.is_none())
        .map(|(c, _)| c)
        .collect();
    let json = serde_json::to_string_pretty(&checked)?;
    std::fs::write(dir.join("claims.json"), json)?;
    Ok(())
}

/// Prints where an experiment wrote its results and each of its claims as PASS/FAIL.
pub fn print_claims(dir: &Path, claims: &[Claim]) {
    println!("wrote {}", dir.display());
    for c in claims {
        println!(
            "  [{}] {} — {}",
            if c.pass { "PASS" } else { "FAIL" },
            c.claim,
            c.ours
        );
    }
}

/// Line colours of every reproduction figure (the matplotlib "tab10" cycle).
pub const PALETTE: [plotters::style::RGBColor; 10] = {
    use plotters::style::RGBColor;
    [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ]
};

#[cfg(test)]
mod tests {
    use super::*;

    /// `cargo xtask list` names every `--exp` value that `reproduce` accepts.
    #[test]
    fn listing_names_every_experiment_and_extra_run() {
        let text = listing();
        for (chapter, _) in CHAPTERS {
            assert!(text.contains(chapter), "{chapter} missing:\n{text}");
        }
        for (exp, _) in ch6::EXPERIMENTS
            .iter()
            .chain(ch8::EXPERIMENTS)
            .chain(ch8::EXTRA_RUNS)
        {
            assert!(
                text.contains(&format!("--exp {exp} ")),
                "{exp} missing:\n{text}"
            );
        }
        assert!(text.contains("(not part of `all`)"));
    }
}
