//! Real PX4 for the end-to-end tests: the SITL build named by `PX4_SITL_BIN`, else the one beside this
//! workspace (`../shared/px4-sitl/bin/px4`), started on a free instance with gcs-cli's PX4 helpers.
//!
//! Without either build a PX4 test says so on stderr and passes without flying; `.ci/run` exports
//! `PX4_SITL_BIN` where the shared build exists, and a set variable that names no runnable build fails the
//! test instead of skipping it.

use std::path::Path;

use gcs_cli::{PX4_SITL_BIN_ENV, Ports, Px4Build, Px4Instance, free_px4_instance};

use crate::workspace_root;

/// The PX4 build to test against; `None` (with a note on stderr naming `test`) when there is none.
pub fn build(test: &str) -> Option<Px4Build> {
    if let Some(build) = Px4Build::from_env() {
        return Some(build.unwrap_or_else(|e| panic!("{test}: {e:#}")));
    }
    let beside = workspace_root().join("../shared/px4-sitl/bin/px4");
    if beside.is_file() {
        return Some(Px4Build::at(&beside).unwrap_or_else(|e| panic!("{test}: {e:#}")));
    }
    eprintln!(
        "{test}: skipped — no PX4 SITL build ({PX4_SITL_BIN_ENV} unset and none at {})",
        beside.display()
    );
    None
}

/// A free PX4 instance (its simulator, API and own ports all unbound).
pub fn free_instance() -> Ports {
    free_px4_instance(0).unwrap_or_else(|e| panic!("{e:#}"))
}

/// Starts PX4 instance `ports` from `build` in `dir/px4-N` at `speed_factor`.
pub fn start(build: &Px4Build, ports: Ports, dir: &Path, speed_factor: f64) -> Px4Instance {
    let workdir = dir.join(format!("px4-{}", ports.instance));
    build
        .start(ports, &workdir, speed_factor, None)
        .unwrap_or_else(|e| panic!("starting PX4: {e:#}"))
}
