//! # vehicle-model
//!
//! The seed paper's nonlinear quadrotor as pure math: no I/O, no async, no MAVLink.
//!
//! Layout:
//! - [`airframe`]: airframe parameters from TOML, validated; mixer and hover trim.
//! - [`environment`]: gravity, ISA atmosphere (its layers to 84.852 km), magnetic field, wind.
//! - [`limits`]: the envelope the model is built for: the ranges sim control and the configuration may
//!   ask of it.
//! - [`battery`]: the pack feeding the motors: current from the rotors' power, sag, charge, the voltage
//!   the motors' speed follows.
//! - [`rotor`]: the first-order actuator dynamic.
//! - [`aero`]: blade flapping, rotor drag, air friction.
//! - [`dynamics`]: Newton–Euler with the rotor gyroscopic moment, ground contact, RK4.
//! - [`vehicle`]: [`Vehicle`], the stepped plant with holds (the paper's manual perturbations).
//! - [`state`]: the integrated state and the ground truth sensors see ([`Truth`]).
//! - [`sensors`]: sensor sample types and models (IMU, magnetometer, barometer, ultrasonic, camera, GPS).
//! - [`target`]: the moving ground target carrying the camera's mark.
//! - [`control`]: the paper's cascade: position → attitude → actuator, each a PID with feedforward.
//! - [`estimate`]: the estimators the reference firmware runs on sensor samples.
pub mod aero;
pub mod airframe;
pub mod battery;
pub mod control;
pub mod dynamics;
pub mod environment;
pub mod estimate;
pub mod limits;
pub mod rotor;
pub mod sensors;
pub mod state;
pub mod target;
pub mod vehicle;

pub use airframe::{Airframe, AirframeError};
pub use environment::Environment;
pub use state::{MotorCommands, ROTOR_COUNT, RigidBodyState, Truth};
pub use vehicle::{Hold, Vehicle};
