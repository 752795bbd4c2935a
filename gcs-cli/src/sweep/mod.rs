//! Monte Carlo sweeps (work in progress): a plan of seeds and variations, each run flown in process.

pub mod plan;
pub mod plot;
pub mod record;
pub mod report;
pub mod runner;
