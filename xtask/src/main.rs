//! `cargo xtask`: reproduction runs, benchmark reports and simulator pictures.
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "xtask", about = "Strong Priors reproduction and tooling")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// List the chapters that `reproduce` knows.
    List,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::List => println!("ch2"),
    }
    Ok(())
}
