//! `cargo xtask`: reproduction runs, benchmark reports, simulator pictures and the planner CLI.
//!
//! Each subcommand lives in its own module; `main` only parses arguments and dispatches.

use clap::{Parser, Subcommand};

mod bench_report;
mod plan;
mod pr2_urdf;
mod reproduce;
mod sim;
mod sim_kitchen2d;
mod sim_kitchen3d;

#[derive(Parser)]
#[command(name = "xtask", about = "Strong Priors reproduction and tooling")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Reproduce a thesis chapter: `cargo xtask reproduce ch2 --profile smoke`.
    Reproduce(reproduce::ReproduceArgs),
    /// Assemble `docs/reproduction/<chapter>.md` from the per-experiment reports of a
    /// `reproduce` run, without rerunning: `cargo xtask reproduce-doc ch8 --results results`.
    ReproduceDoc(reproduce::doc::ReproduceDocArgs),
    /// List the chapters and experiments that `reproduce` knows.
    List,
    /// Render a pushing rollout: `cargo xtask sim push14 --random --seed 1 --out push.gif`.
    Sim(sim::SimArgs),
    /// Run the criterion benches and write `docs/performance.md`.
    BenchReport(bench_report::BenchReportArgs),
    /// Solve plain PDDL and print the plan: `cargo xtask plan --domain d.pddl --problem p.pddl`.
    Plan(plan::PlanArgs),
    /// Derive the shipped PR2 URDF from the reference facts: `cargo xtask pr2-urdf`.
    Pr2Urdf(pr2_urdf::Pr2UrdfArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Reproduce(args) => reproduce::run(&args),
        Cmd::ReproduceDoc(args) => reproduce::doc::run(&args),
        Cmd::Sim(args) => sim::run(&args),
        Cmd::BenchReport(args) => bench_report::run(&args),
        Cmd::Plan(args) => plan::run(&args),
        Cmd::Pr2Urdf(args) => pr2_urdf::run(&args),
        Cmd::List => {
            print!("{}", reproduce::listing());
            Ok(())
        }
    }
}
