//! Test helpers: the shipped airframes, loaded the way the commands load them.

use std::path::PathBuf;

use vehicle_model::Airframe;

/// Path of a file under the workspace's `fixtures/airframes/`.
pub(crate) fn airframe_path(file: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../fixtures/airframes")
        .join(file)
}

/// The PX4 Iris-like X quad (outputs: 0 front-right CCW, 1 rear-left CCW, 2 front-left CW, 3 rear-right CW).
pub(crate) fn iris_x() -> Airframe {
    Airframe::load(&airframe_path("iris-x.toml")).expect("fixtures/airframes/iris-x.toml loads")
}

/// The paper-like + quad.
pub(crate) fn paper_plus() -> Airframe {
    Airframe::load(&airframe_path("paper-plus.toml"))
        .expect("fixtures/airframes/paper-plus.toml loads")
}
