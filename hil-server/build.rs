//! Build script: the commit the binary is built from, as `HIL_BUILD_COMMIT` (`git rev-parse HEAD`;
//! `unknown` outside a git checkout), for the recording's metadata. Reruns when HEAD moves (a commit, a
//! checkout), not on edits: a build from a modified tree names the commit it started from.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let output = Command::new("git").args(args).output().ok()?;
    if !output.status.success() {
        return None;
    }
    let text = String::from_utf8(output.stdout).ok()?;
    Some(text.trim().to_owned()).filter(|t| !t.is_empty())
}

fn main() {
    let commit = git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".to_owned());
    println!("cargo:rustc-env=HIL_BUILD_COMMIT={commit}");
    // HEAD names the branch; logs/HEAD changes with every commit and checkout of this worktree.
    for file in ["HEAD", "logs/HEAD"] {
        if let Some(path) = git(&["rev-parse", "--path-format=absolute", "--git-path", file]) {
            println!("cargo:rerun-if-changed={path}");
        }
    }
}
