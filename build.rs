//! Records which code a build is: the git commit and whether the checkout had changes not
//! committed (`SETTLE_GIT_COMMIT`, `SETTLE_GIT_DIRTY`), and the compiler
//! (`SETTLE_RUSTC`). Every attempt keeps them (issue 26: provenance). Outside a git
//! checkout the commit is "unknown".

use std::process::Command;

fn run(cmd: &str, args: &[&str]) -> Option<String> {
    let o = Command::new(cmd).args(args).output().ok()?;
    o.status.success().then(|| String::from_utf8_lossy(&o.stdout).trim().to_string())
}

fn main() {
    // again whenever the checkout or the sources change (a directory is scanned whole)
    for p in
        [".git/HEAD", ".git/index", ".git/refs", "src", "crates", "migrations", "Cargo.toml", "Cargo.lock"]
    {
        println!("cargo:rerun-if-changed={p}");
    }
    let commit = run("git", &["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".into());
    let dirty = run("git", &["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".into());
    let version = run(&rustc, &["--version"]).unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=SETTLE_GIT_COMMIT={commit}");
    println!("cargo:rustc-env=SETTLE_GIT_DIRTY={dirty}");
    println!("cargo:rustc-env=SETTLE_RUSTC={version}");
}
