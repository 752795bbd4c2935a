//! The simulated vehicle: an airframe, its state, its environment, stepped by RK4.
//!
//! OWNER: physics helper. Signatures below are the contract other crates code against.
