//! Records the commit this binary was built from (`XTASK_BUILD_ID`: short SHA, `+dirty` when
//! tracked source files differed from it), so a report names the code that produced it even
//! when the binary runs after the working tree has moved on. Only the compiled sources count
//! (the paths below): the run data under `runs/` and the docs change while runs are going and
//! say nothing about the code.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    Command::new("git")
        .args(args)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
}

fn main() {
    let id = match git(&["rev-parse", "--short", "HEAD"]) {
        Some(sha) if !sha.is_empty() => {
            let dirty = git(&[
                "status",
                "--porcelain",
                "--untracked-files=no",
                "--",
                ":/crates",
                ":/sims",
                ":/benches",
                ":/xtask",
                ":/Cargo.toml",
                ":/Cargo.lock",
            ])
            .is_some_and(|s| !s.is_empty());
            if dirty {
                format!("{sha}+dirty")
            } else {
                sha
            }
        }
        _ => "unknown".into(),
    };
    println!("cargo:rustc-env=XTASK_BUILD_ID={id}");
    // Rerun on a new commit or index, and on any source change (a directory is scanned
    // recursively), so `+dirty` stays true to the sources compiled.
    if let Some(dir) = git(&["rev-parse", "--absolute-git-dir"]) {
        println!("cargo:rerun-if-changed={dir}/HEAD");
        println!("cargo:rerun-if-changed={dir}/index");
    }
    for path in ["../crates", "../sims", "../benches", "src", "../Cargo.toml"] {
        println!("cargo:rerun-if-changed={path}");
    }
}
